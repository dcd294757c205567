"""The model-based ground truth of §III-A: the Riccati recursions (7)-(9), the frozen-time DARE, the
Q-function matrix (13)-(19), stability and Lyapunov costs, and an independent CasADi QP check."""
