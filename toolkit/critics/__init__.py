"""The methods that choose the impedance gains: model-free critics and model-based baselines."""
