"""Numba's on-disk cache never serves a kernel compiled against old callees (issue 14, 7)."""

import os
import shutil
import subprocess
import sys

from forearm_sim import _numba_cache

SCRIPT = """
import forearm_sim.muscle.curves
from forearm_sim.muscle.musculotendon import Musculotendon, equilibrium_kernel
from forearm_sim.muscle.parameters import fpl

assert forearm_sim.muscle.curves.__file__.startswith({root!r}), forearm_sim.muscle.curves.__file__
m = Musculotendon(fpl())
length, status = equilibrium_kernel(m.packed, m.reference_mtu_length(), 1.0)
print(repr(float(length)))
"""

# An edit of a callee in another module than the kernel: half the force-length curve.
EDIT = """

_unedited_force_length = force_length


@njit(cache=True)
def force_length(x, width_short, width_long):
    f, df = _unedited_force_length(x, width_short, width_long)
    return 0.5 * f, 0.5 * df
"""


def test_a_cached_kernel_is_recompiled_when_a_callee_in_another_module_changes(tmp_path):
    root = tmp_path / "src"
    shutil.copytree(
        _numba_cache.PACKAGE_DIR,
        root / "forearm_sim",
        ignore=shutil.ignore_patterns("__pycache__", "*.nbi", "*.nbc"),
    )
    env = {k: v for k, v in os.environ.items() if not k.startswith("NUMBA_")}
    env["PYTHONPATH"] = str(root)

    def equilibrium(cache):
        proc = subprocess.run(
            [sys.executable, "-c", SCRIPT.format(root=str(root))],
            env={**env, "NUMBA_CACHE_DIR": str(tmp_path / cache)},
            cwd=tmp_path,
            capture_output=True,
            text=True,
        )
        assert proc.returncode == 0, proc.stderr
        return float(proc.stdout)

    before = equilibrium("cache")  # compiles and fills the cache
    with open(root / "forearm_sim" / "muscle" / "curves.py", "a") as f:
        f.write(EDIT)
    cached = equilibrium("cache")  # the same cache directory, after the edit
    fresh = equilibrium("fresh")  # an empty cache: a fresh compile
    assert fresh != before  # the edit matters...
    assert cached == fresh  # ...and the cache did not hide it
