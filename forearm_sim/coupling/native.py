"""Where the MuJoCo structs keep what the native Hill callbacks read.

The callbacks of the actuator plugin in :mod:`forearm_sim.coupling.callbacks` are numba
``@cfunc``\\ s that MuJoCo calls with raw ``mjModel*``/``mjData*`` pointers, without the
GIL. They need the byte offsets of a few fields. These come from MuJoCo's own
declarations of its structs, ``mujoco.introspect.structs`` (the source its Python
bindings are generated from): each struct becomes a ``ctypes.Structure`` with the
platform's C layout, and a field's offset is ctypes'. At import every offset is checked
once against the live bindings (a pointer field must hold the address of the array the
binding exposes, a scalar its value), and
every field's declared type must be the one the kernels read (``mjtNum`` as float64,
``int`` as int32, ``mjtSize`` as int64); anything else raises :class:`ImportError`
naming the field. Nothing is read outside a struct.
"""

from __future__ import annotations

import ctypes
import functools

import mujoco
import numpy as np

try:
    from mujoco.introspect import ast_nodes, structs
except ModuleNotFoundError:  # an older MuJoCo (3.2.7: none) ships no declarations
    raise ImportError(
        f"forearm-sim needs mujoco.introspect, which MuJoCo {mujoco.__version__} lacks; "
        "install the version pyproject.toml pins (pip install 'mujoco>=4.1,<4.2')"
    ) from None

MODEL_POINTERS = {  # field -> the C type of its elements, as the kernels read them
    "numeric_adr": "int",
    "numeric_size": "int",
    "numeric_data": "mjtNum",
    "actuator_trnid": "int",
    "actuator_actadr": "int",
    "actuator_dynprm": "mjtNum",
    "actuator_biasprm": "mjtNum",
    "actuator_plugin": "int",
    "actuator_actnum": "int",
    "actuator_group": "int",
}
DATA_POINTERS = {
    "act": "mjtNum",
    "ctrl": "mjtNum",
    "ten_length": "mjtNum",
    "ten_velocity": "mjtNum",
    "actuator_force": "mjtNum",
    "act_dot": "mjtNum",
}
MODEL_SIZES = ("nu", "nout", "na", "ntendon", "nnumeric", "nnumericdata")  # mjtSize
MODEL_SCALARS = {"opt.timestep": "mjtNum", "opt.integrator": "int", "opt.disableactuator": "int"}
DATA_SCALARS = {"time": "mjtNum"}

# C value types of MuJoCo's structs -> ctypes; what each element type must be in numpy.
_VALUES = {
    "mjtNum": ctypes.c_double,
    "mjtSize": ctypes.c_int64,
    "int": ctypes.c_int,
    "float": ctypes.c_float,
    "mjtBool": ctypes.c_ubyte,
    "mjtByte": ctypes.c_ubyte,
    "char": ctypes.c_char,
    "size_t": ctypes.c_size_t,
    "uintptr_t": ctypes.c_size_t,
    "uint64_t": ctypes.c_uint64,
}
_NUMPY = {"mjtNum": np.float64, "int": np.int32, "mjtSize": np.int64}

_PROBE = """
<mujoco>
  <custom><numeric name="a" data="1 2 3"/><numeric name="b" data="4"/></custom>
  <worldbody>
    <site name="s0"/>
    <body><joint name="j" axis="0 1 0"/><geom size="0.1" mass="1"/>
      <site name="s1" pos="0 0 1"/></body>
  </worldbody>
  <tendon><spatial name="t"><site site="s0"/><site site="s1"/></spatial></tendon>
  <actuator>
    <general name="u0" tendon="t" dyntype="integrator" gainprm="0"/>
    <general name="u1" tendon="t" gainprm="0"/>
  </actuator>
</mujoco>
"""


def _ctype(node, where: str):
    """The ctypes type of a declared field type."""
    if isinstance(node, ast_nodes.PointerType):
        return ctypes.c_void_p
    if isinstance(node, ast_nodes.ArrayType):
        return _ctype(node.inner_type, where) * int(np.prod(node.extents))
    if isinstance(node, (ast_nodes.AnonymousStructDecl, ast_nodes.AnonymousUnionDecl)):
        return _layout(node.fields, where, union=isinstance(node, ast_nodes.AnonymousUnionDecl))
    if node.name in _VALUES:
        return _VALUES[node.name]
    if node.name in structs.STRUCTS:
        return _structure(node.name)
    raise ImportError(f"forearm-sim: no C layout for type {node.name!r} of {where}")


def _layout(fields, where: str, *, union: bool = False):
    base = ctypes.Union if union else ctypes.Structure
    members = [(f.name, _ctype(f.type, f"{where}.{f.name}")) for f in fields]
    return type(where.replace(".", "_"), (base,), {"_fields_": members})


@functools.cache
def _structure(name: str):
    """MuJoCo's struct ``name`` as a ``ctypes.Structure``, from its declaration."""
    return _layout(structs.STRUCTS[name].fields, name)


def _field(struct: str, dotted: str):
    """(declaration, byte offset) of a field, e.g. ``("mjModel", "opt.timestep")``."""
    offset, decl, name = 0, None, struct
    for part in dotted.split("."):
        fields = structs.STRUCTS[name].fields
        decl = next((f for f in fields if f.name == part), None)
        if decl is None:
            raise ImportError(f"forearm-sim: MuJoCo {mujoco.__version__} has no {struct}.{dotted}")
        offset += getattr(_structure(name), part).offset
        name = getattr(decl.type, "name", None)
    return decl, offset


def _element_type(struct: str, field: str, decl, expected: str) -> None:
    node = decl.type.inner_type if isinstance(decl.type, ast_nodes.PointerType) else decl.type
    if getattr(node, "name", None) != expected:
        raise ImportError(
            f"forearm-sim: {struct}.{field} is declared {node}, the native callbacks read "
            f"{expected} in MuJoCo {mujoco.__version__}"
        )


def _check(name: str, ok: bool) -> None:
    if not ok:
        raise ImportError(
            f"forearm-sim: the layout of {name} computed from MuJoCo {mujoco.__version__}'s "
            "declarations does not match its Python bindings"
        )


def find_offsets() -> dict[str, int]:
    """Byte offsets of the fields the native callbacks read, keyed ``m.<name>``/``d.<name>``,
    each checked against a live model and data."""
    model = mujoco.MjModel.from_xml_string(_PROBE)
    data = mujoco.MjData(model)
    model.opt.timestep, data.time = 0.0123456789, 98765.4321
    mujoco.mj_forward(model, data)
    off = {}
    for struct, owner, prefix, pointers in (
        ("mjModel", model, "m.", MODEL_POINTERS),
        ("mjData", data, "d.", DATA_POINTERS),
    ):
        base = owner._address
        for name, ctype in pointers.items():
            decl, o = _field(struct, name)
            _element_type(struct, name, decl, ctype)
            array = getattr(owner, name)
            _check(f"{struct}.{name}", array.dtype == _NUMPY[ctype])
            held = ctypes.c_void_p.from_address(base + o).value
            _check(f"{struct}.{name}", array.size > 0 and held == array.ctypes.data)
            off[prefix + name] = o
    for name in MODEL_SIZES:
        decl, o = _field("mjModel", name)
        _element_type("mjModel", name, decl, "mjtSize")
        held = ctypes.c_int64.from_address(model._address + o).value
        _check(f"mjModel.{name}", held == getattr(model, name))
        off["m." + name] = o
    for struct, owner, prefix, scalars in (
        ("mjModel", model, "m.", MODEL_SCALARS),
        ("mjData", data, "d.", DATA_SCALARS),
    ):
        for dotted, ctype in scalars.items():
            decl, o = _field(struct, dotted)
            _element_type(struct, dotted, decl, ctype)
            value = functools.reduce(getattr, dotted.split("."), owner)
            held = _VALUES[ctype].from_address(owner._address + o).value
            _check(f"{struct}.{dotted}", held == value)
            off[prefix + dotted] = o
    # mjData.warning: mjWarningStat[mjNWARNING], each {int lastinfo; int number}.
    decl, o = _field("mjData", "warning")
    stat = _structure("mjWarningStat")
    w = int(mujoco.mjtWarning.mjWARN_BADCTRL)
    data.warning[w].number = 12345
    number = ctypes.c_int.from_address(
        data._address + o + w * ctypes.sizeof(stat) + stat.number.offset
    )
    _check("mjData.warning", (ctypes.sizeof(stat), stat.number.offset) == (8, 4))
    _check("mjData.warning", number.value == 12345)
    data.warning[w].number = 0
    off["d.warning"] = o
    return off
