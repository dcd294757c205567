"""The model-based ground truth of §III-A: the Riccati recursions (7)-(9), the frozen-time DARE, the
Q-function matrix (13)-(19), stability and Lyapunov costs, the certificate of a time-varying closed loop
(transition growth, time-varying Lyapunov, slow variation, monodromy), and an independent CasADi QP check."""
