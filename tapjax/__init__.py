"""tapjax: TAP (Target value As Potential) reward shaping for JAX/MJX off-policy RL."""

__version__ = "0.1.0"
