"""Imports every built-in capture method so that it registers itself.

Each method module registers with :func:`capture.plan.register_method`; add new
methods here (one import line each).
"""

from . import brute_force  # noqa: F401
from . import adaptive  # noqa: F401
from .cs import methods as _cs_methods  # noqa: F401
from . import fixed_block  # noqa: F401
