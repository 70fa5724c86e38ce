"""Where the MuJoCo structs keep what the native Hill callbacks read.

The callbacks of :mod:`forearm_sim.coupling.callbacks` are numba ``@cfunc``\\ s that MuJoCo calls
with raw ``mjModel*``/``mjData*`` pointers, without the GIL. They need the byte offsets
of a few fields. These are found at import by probing live structs through the Python
bindings, never assumed: a pointer field's offset is where the struct holds the address
of the array the binding exposes (``model.numeric_data`` ...); a scalar's offset is the
only 8 bytes that change when the binding sets it to a new value; a size's offset is read
from ``mjmodel.h`` of the installed MuJoCo and checked against two models of different
sizes. Anything not found exactly once raises :class:`ImportError` naming the field.
"""

from __future__ import annotations

import ctypes
import re
from pathlib import Path

import mujoco
import numpy as np

_SCAN_BYTES = 1 << 20  # mjData holds the solver statistics inline (~200 kB) before its arrays
_MODEL_SCAN_BYTES = 1 << 14  # mjModel: sizes, options, then ~1000 pointers

MODEL_POINTERS = (
    "numeric_adr",
    "numeric_size",
    "numeric_data",
    "actuator_trnid",
    "actuator_actadr",
    "actuator_dynprm",
    "actuator_biasprm",
)
DATA_POINTERS = ("act", "ctrl", "ten_length", "ten_velocity")
MODEL_SIZES = ("nu", "na", "ntendon", "nnumeric", "nnumericdata")

_PROBE = """
<mujoco>
  <custom><numeric name="a" data="1 2 3"/><numeric name="b" data="4"/></custom>
  <worldbody>
    <site name="s0"/>
    <body><joint name="j" axis="0 1 0"/><geom size="0.1" mass="1"/>
      <site name="s1" pos="0 0 1"/></body>
  </worldbody>
  <tendon><spatial name="t"><site site="s0"/><site site="s1"/></spatial>
    <fixed name="f"><joint joint="j" coef="1"/></fixed></tendon>
  <actuator>
    <general name="u0" tendon="t" dyntype="user" gainprm="0" dynprm="1"/>
    <general name="u1" tendon="t" gainprm="0" biastype="user" biasprm="1"/>
    <general name="u2" tendon="f" dyntype="integrator" gainprm="0"/>
  </actuator>
</mujoco>
"""


def _words(address: int, nbytes: int = _SCAN_BYTES) -> np.ndarray:
    return np.ctypeslib.as_array((ctypes.c_uint64 * (nbytes // 8)).from_address(address))


def _pointer_fields(header: str, struct: str) -> list[str]:
    """Names of the pointer fields of a struct in declaration order, from its header."""
    text = (Path(mujoco.__file__).parent / "include" / "mujoco" / header).read_text()
    body = text[text.index(f"typedef struct {struct}_ {{") :]
    body = body[: body.index(f"}} {struct};")]
    return re.findall(r"^\s*[\w ]+\*\s*(\w+);", body, flags=re.MULTILINE)


def _pointer_offset(structs, name: str, nbytes: int, order: list[str]) -> int:
    """The offset at which every probed struct holds the address of its array ``name``.

    An empty array can share the address of its neighbour, so a candidate must also hold
    the neighbouring field (by ``order``, from the header) at +-8 bytes.

    The first struct is searched page by page and the search stops at the first page that
    holds a verified candidate: reading on past the struct's end touches memory that may
    not be mapped (a large ``mjData`` is its own mmap; in a thread's arena what follows it
    often is not mapped, and a scan of ``nbytes`` at once crashed there). The other
    structs are then checked at that offset only.
    """
    i = order.index(name)
    neighbours = [(n, d) for n, d in ((order[i - 1], -8), (order[i + 1], 8)) if i > 0]

    def holds(address, wrapper, word):
        if ctypes.c_uint64.from_address(address + 8 * word).value != (
            getattr(wrapper, name).ctypes.data
        ):
            return False
        for n, d in neighbours:
            arr = getattr(wrapper, n, None)
            if isinstance(arr, np.ndarray) and arr.size:
                if ctypes.c_uint64.from_address(address + 8 * word + d).value == arr.ctypes.data:
                    return True
        return False

    (address, wrapper), others = structs[0], structs[1:]
    page = 4096
    found = []
    for start in range(0, nbytes, page):
        # A page of words plus one word either side for the neighbour check.
        words = _words(address + start, page)
        target = getattr(wrapper, name).ctypes.data
        for c in np.flatnonzero(words == target):
            word = start // 8 + int(c)
            if word > 0 and holds(address, wrapper, word):
                found.append(word)
        if found:
            break
    found = [w for w in found if all(holds(a, wr, w) for a, wr in others)]
    if len(found) != 1:
        raise ImportError(
            f"forearm-sim: cannot locate mjModel/mjData field {name!r} "
            f"in MuJoCo {mujoco.__version__}"
        )
    return found[0] * 8


def _changed_offset(struct_address: int, setter, name: str, nbytes: int = 4096) -> int:
    before = _words(struct_address, nbytes).copy()
    setter()
    hits = np.flatnonzero(_words(struct_address, nbytes) != before)
    if hits.size != 1:
        raise ImportError(
            f"forearm-sim: cannot locate field {name!r} in MuJoCo "
            f"{mujoco.__version__} ({hits.size} candidates)"
        )
    return int(hits[0]) * 8


def _size_offsets() -> dict[str, int]:
    header = Path(mujoco.__file__).parent / "include" / "mujoco" / "mjmodel.h"
    text = header.read_text()
    body = text[text.index("typedef struct mjModel_ {") :]
    names = []
    for line in body.splitlines()[1:]:
        m = re.match(r"\s*mjtSize\s+(\w+);", line)
        if m:
            names.append(m.group(1))
        elif line.strip() and not line.strip().startswith("//"):
            break
    return {n: 8 * names.index(n) for n in MODEL_SIZES if n in names}


def find_offsets() -> dict[str, int]:
    """Byte offsets of the fields the native callbacks read, keyed ``m.<name>``/``d.<name>``."""
    model = mujoco.MjModel.from_xml_string(_PROBE)
    data = mujoco.MjData(model)
    other = mujoco.MjModel.from_xml_string(
        _PROBE.replace('<numeric name="b" data="4"/>', "")
        .replace('<fixed name="f"><joint joint="j" coef="1"/></fixed>', "")
        .replace('<general name="u2" tendon="f" dyntype="integrator" gainprm="0"/>', "")
    )
    other_data = mujoco.MjData(other)
    off = {}
    models = [(m._address, m) for m in (model, other)]
    datas = [(d._address, d) for d in (data, other_data)]
    model_order = _pointer_fields("mjmodel.h", "mjModel")
    data_order = _pointer_fields("mjdata.h", "mjData")
    for name in MODEL_POINTERS:
        off["m." + name] = _pointer_offset(models, name, _MODEL_SCAN_BYTES, model_order)
    for name in DATA_POINTERS:
        off["d." + name] = _pointer_offset(datas, name, _SCAN_BYTES, data_order)

    def set_timestep():
        model.opt.timestep = 0.123456789

    def set_integrator():
        model.opt.integrator = mujoco.mjtIntegrator.mjINT_RK4

    def set_time():
        data.time = 98765.4321

    off["m.opt.timestep"] = _changed_offset(model._address, set_timestep, "opt.timestep")
    # opt.integrator is an int: its 4 bytes sit inside one changed 8-byte word.
    word = _changed_offset(model._address, set_integrator, "opt.integrator")
    lo = ctypes.c_int32.from_address(model._address + word).value
    off["m.opt.integrator"] = word if lo == int(mujoco.mjtIntegrator.mjINT_RK4) else word + 4
    off["d.time"] = _changed_offset(data._address, set_time, "time", nbytes=off["d.act"])
    w = int(mujoco.mjtWarning.mjWARN_BADCTRL)

    def set_warning():
        data.warning[w].number = 12345

    word = _changed_offset(data._address, set_warning, "warning", nbytes=off["d.act"])
    # mjWarningStat is {int lastinfo; int number}: the array is 8-byte aligned here.
    if ctypes.c_int32.from_address(data._address + word + 4).value != 12345:
        raise ImportError(
            f"forearm-sim: cannot locate mjData.warning in MuJoCo {mujoco.__version__}"
        )
    off["d.warning"] = word - 8 * w
    sizes = _size_offsets()
    for name in MODEL_SIZES:
        o = sizes.get(name)
        ok = o is not None and all(
            ctypes.c_int64.from_address(m._address + o).value == getattr(m, name)
            for m in (model, other)
        )
        if not ok:
            raise ImportError(
                f"forearm-sim: cannot locate mjModel.{name} in MuJoCo {mujoco.__version__}"
            )
        off["m." + name] = o
    return off
