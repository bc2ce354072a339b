"""fenicsx-drape: explicit finite element draping of woven composite reinforcements.

A hypoelastic stress-resultant shell (membrane resultants N and bending moments M updated
incrementally in two fibre frames) in an explicit central-difference loop on Debian's FEniCSx.
"""

__version__ = "0.1.0"

# compat first: before any kernel compiles it fixes numba 0.56's slow inlining (Debian 12) and
# locks numba's cache saves (concurrent compiles of one function must not share a cache file)
from . import compat  # noqa: E402,F401
