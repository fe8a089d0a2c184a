"""utm: certified safety radii for UAV pairs under delayed, lossy, noisy links."""

__version__ = "0.1.0"
