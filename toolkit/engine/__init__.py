"""The compiled engine of Algorithm 2: small dense linear algebra (``linalg``), the closed loop (1)/(50)/(51)
and the cost (44) (``loop``), the exploration noise (43) (``noise``), the score against the ground truth
(``score``), the protocol a compiled method plugs in by (``protocol``), the per-step driver
(``stepwise``) and the fused ensemble driver (``fused``); the compile flags in ``config``."""
