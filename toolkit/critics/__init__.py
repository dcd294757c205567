"""The methods that choose the impedance gains: model-free critics and model-based baselines, each with
its compiled step beside it, and the registry of their names (``registry``)."""
