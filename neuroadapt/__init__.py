"""neuroadapt: neural and classical adaptive control in one batched closed loop."""
__version__ = "0.1.0"
