"""MOCA-Drake: a Drake simulation of the MOCA loco-manipulation teleoperation framework.

Wu, Balatti, Lorenzini, Zhao, Kim, Ajoudani, "A Teleoperation Interface for Loco-Manipulation
Control of Mobile Collaborative Robotic Assistant", IEEE RA-L 4(4), 2019.
"""

__version__ = "0.1.0"

# numba's cache keyed by the sources its kernels are compiled from (before any kernel is defined).
from moca_drake import numba_cache as _numba_cache  # noqa: E402

_numba_cache.Configure()
