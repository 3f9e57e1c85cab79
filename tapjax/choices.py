"""The names a run configuration may choose, as plain data: what ``tapjax.config`` (and so the
CLI's help) offers and checks. This module imports nothing; each implementation's registry is
checked against it (tests/test_imports.py): ``tapjax.agents`` against ``ALGOS``,
``tapjax.shaping.METHODS`` against ``SHAPINGS``, ``tapjax.shaping.hurl`` against
``HURL_HEURISTICS``, ``tapjax.networks`` against ``MATMUL_DTYPES``. Task names live in
``tapjax.tasks``, the task table (data as well).
"""

ALGOS = ("td3", "d4pg", "sac")
"""Base algorithms (``tapjax.agents``)."""

DEFAULT_POLICY_FREQ = {"td3": 2, "d4pg": 1, "sac": 1}
"""Each algorithm's actor/target update period, which ``TrainConfig.policy_freq = 0`` resolves
to (``tapjax.config.resolve``): TD3's delayed actor (paper Table 1), D4PG's and SAC's every
update."""

SHAPINGS = ("base", "tap-self", "tap-same", "tap-cross", "hurl", "dpbrs")
"""Shaping methods (``tapjax.shaping.METHODS``)."""

HURL_HEURISTICS = ("mc", "critic")
"""HuRL's heuristics (``tapjax.shaping.hurl``): Monte-Carlo regression, or the prior's critic."""

MATMUL_DTYPES = ("float32", "bfloat16")
"""Input dtypes of the networks' matmuls (``TrainConfig.matmul_dtype``; ``tapjax.networks``)."""

TAP_CRITICS = ("min", "q1")
"""TD3's target critic in TAP's potential: the twins' minimum or Q1'."""
