"""Thread policy of the numba kernels, applied before the first parallel launch.

The fast kernels launch many short parallel regions (one per dependency depth, about 200
per level on the merge grid). With OpenMP's default spin-waiting, idle threads burn the
cores that the working thread needs whenever the machine is shared (measured here on 2
shared cores: one adjoint objective evaluation at 250,000 states took 10.8 s with the
default policy and 2.4 s with ``OMP_WAIT_POLICY=PASSIVE``). The variable is only set if
the user has not set it, and only takes effect if OpenMP was not started before.
"""

from __future__ import annotations

import os

__all__: list[str] = []

os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")
