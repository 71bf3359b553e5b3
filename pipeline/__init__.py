"""Optimal build pose, CAD and clearance proofs for planar mechanisms fabricated fully assembled."""
__version__ = "0.1.0"
__all__ = ["__version__"]
