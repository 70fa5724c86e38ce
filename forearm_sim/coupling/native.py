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
import re
from pathlib import Path

import mujoco
import numpy as np
from llvmlite import binding as llvm
from llvmlite import ir
from numba import carray, njit, types
from numba.core import cgutils
from numba.core.extending import intrinsic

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
    "actuator_ctrladr": "int",
    "actuator_outadr": "int",
    "actuator_trntype": "int",
    "actuator_dyntype": "int",
    "actuator_gaintype": "int",
    "actuator_biastype": "int",
    "actuator_actearly": "mjtBool",
    "actuator_gear": "mjtNum",
    "name_actuatoradr": "int",
    "name_numericadr": "int",
}
DATA_POINTERS = {
    "act": "mjtNum",
    "ctrl": "mjtNum",
    "ten_length": "mjtNum",
    "ten_velocity": "mjtNum",
    "actuator_force": "mjtNum",
    "act_dot": "mjtNum",
}
MODEL_SIZES = (  # mjtSize
    "nu",
    "nout",
    "na",
    "ntendon",
    "nnumeric",
    "nnumericdata",
    "nactuator",
    "nnames",
    "nplugin",
)
MODEL_SCALARS = {"opt.timestep": "mjtNum", "opt.integrator": "int", "opt.disableactuator": "int"}
DATA_SCALARS = {"time": "mjtNum", "nplugin": "int"}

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
_NUMPY = {"mjtNum": np.float64, "int": np.int32, "mjtSize": np.int64, "mjtBool": np.bool_}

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
    # mjModel.names: the names, each ending in NUL (the bindings give them as bytes).
    decl, o = _field("mjModel", "names")
    _element_type("mjModel", "names", decl, "char")
    held = ctypes.c_void_p.from_address(model._address + o).value
    _check("mjModel.names", ctypes.string_at(held, model.nnames) == model.names)
    off["m.names"] = o
    # mjData.plugin_data: one uintptr_t per plugin instance, the instance's own memory
    # (the probe has no plugin; forearm_sim.coupling.plugin checks it on one that has).
    decl, o = _field("mjData", "plugin_data")
    _element_type("mjData", "plugin_data", decl, "uintptr_t")
    off["d.plugin_data"] = o
    return off


# --- reading the structs from native code -----------------------------------------------


@intrinsic
def _address(typingctx, ptr):
    def codegen(context, builder, signature, args):
        return builder.ptrtoint(args[0], ir.IntType(64))

    return types.int64(types.voidptr), codegen


def _pointer_intrinsic(dtype):
    @intrinsic
    def cast(typingctx, address):
        sig = types.CPointer(dtype)(types.int64)

        def codegen(context, builder, signature, args):
            return builder.inttoptr(args[0], context.get_value_type(sig.return_type))

        return sig, codegen

    return cast


_f64p = _pointer_intrinsic(types.float64)
_u8p = _pointer_intrinsic(types.uint8)
_i64p = _pointer_intrinsic(types.int64)
_i32p = _pointer_intrinsic(types.int32)


@njit(inline="always")
def _f64(base, offset, n):
    return carray(_f64p(_i64p(base + offset)[0]), (n,))


@njit(inline="always")
def _i32(base, offset, n):
    return carray(_i32p(_i64p(base + offset)[0]), (n,))


@njit(inline="always")
def _u8(base, offset, n):
    return carray(_u8p(_i64p(base + offset)[0]), (n,))


@njit(inline="always")
def _i64(address, n):
    """The int64 array of ``n`` at ``address`` (e.g. mjData.plugin_data: uintptr_t)."""
    return carray(_i64p(address), (n,))


def _mujoco_library() -> Path:
    """The MuJoCo library the bindings load (the same loaded copy: dlopen shares it)."""
    folder = Path(mujoco.__file__).parent
    for pattern in ("libmujoco.so*", "libmujoco*.dylib", "mujoco*.dll"):
        found = sorted(folder.glob(pattern))
        if found:
            return found[0]
    raise ImportError(f"forearm-sim: no MuJoCo library in {folder} to read the callback slots")


_LIBRARY_PATH = _mujoco_library()
_LIBRARY = ctypes.CDLL(str(_LIBRARY_PATH))
# The callbacks call mju_warning by name; the JIT links the name against this library
# when it compiles or loads them from the cache (no process's address is baked in).
llvm.load_library_permanently(str(_LIBRARY_PATH))


@intrinsic(prefer_literal=True)
def _mju_warning(typingctx, text, actuator):
    """Calls MuJoCo's ``mju_warning(text, actuator)``: ``text`` a string literal with one
    ``%d``. It reaches ``mju_user_warning`` if one is set (e.g.
    ``mujoco.set_mju_user_warning(logging.getLogger("mujoco").warning)``), else MuJoCo
    prints it to stderr and appends it to ``MUJOCO_LOG.TXT``, as for its own warnings."""
    if not isinstance(text, types.StringLiteral):
        return None
    message = text.literal_value

    def codegen(context, builder, signature, args):
        char_p = ir.IntType(8).as_pointer()
        fn = cgutils.get_or_insert_function(
            builder.module, ir.FunctionType(ir.VoidType(), [char_p], var_arg=True), "mju_warning"
        )
        builder.call(fn, [context.insert_const_string(builder.module, message), args[1]])
        return context.get_dummy_value()

    return types.void(text, types.int32), codegen


@intrinsic(prefer_literal=True)
def _mju_warning_s(typingctx, text, name):
    """Calls ``mju_warning(text, name)``: ``text`` a string literal with one ``%s``,
    ``name`` the address (int64) of a NUL-terminated string (a name in mjModel.names)."""
    if not isinstance(text, types.StringLiteral):
        return None
    message = text.literal_value

    def codegen(context, builder, signature, args):
        char_p = ir.IntType(8).as_pointer()
        fn = cgutils.get_or_insert_function(
            builder.module, ir.FunctionType(ir.VoidType(), [char_p], var_arg=True), "mju_warning"
        )
        pointer = builder.inttoptr(args[1], char_p)
        builder.call(fn, [context.insert_const_string(builder.module, message), pointer])
        return context.get_dummy_value()

    return types.void(text, types.int64), codegen


@intrinsic
def _mju_malloc(typingctx, nbytes):
    """MuJoCo's ``mju_malloc(nbytes)``, as an address (0 if it failed)."""

    def codegen(context, builder, signature, args):
        void_p = ir.IntType(8).as_pointer()
        fn = cgutils.get_or_insert_function(
            builder.module, ir.FunctionType(void_p, [ir.IntType(64)]), "mju_malloc"
        )
        return builder.ptrtoint(builder.call(fn, [args[0]]), ir.IntType(64))

    return types.int64(types.int64), codegen


@intrinsic
def _mju_free(typingctx, address):
    """MuJoCo's ``mju_free`` of an address from :func:`_mju_malloc`."""

    def codegen(context, builder, signature, args):
        void_p = ir.IntType(8).as_pointer()
        fn = cgutils.get_or_insert_function(
            builder.module, ir.FunctionType(ir.VoidType(), [void_p]), "mju_free"
        )
        builder.call(fn, [builder.inttoptr(args[0], void_p)])
        return context.get_dummy_value()

    return types.void(types.int64), codegen


@intrinsic
def _cas(typingctx, address, expected, value):
    """Atomically: if the int64 at ``address`` is ``expected``, writes ``value``; returns 1
    if it did, else 0 (LLVM's cmpxchg, sequentially consistent)."""

    def codegen(context, builder, signature, args):
        pointer = builder.inttoptr(args[0], ir.IntType(64).as_pointer())
        result = builder.cmpxchg(pointer, args[1], args[2], "seq_cst", "seq_cst")
        return builder.zext(builder.extract_value(result, 1), ir.IntType(64))

    return types.int64(types.int64, types.int64, types.int64), codegen


def _global_address(symbol: str):
    """An intrinsic giving the address the JIT links ``symbol`` to (registered with
    ``llvm.add_symbol`` before any code using it is compiled or loaded from the cache:
    cached code names the symbol, not a process's address)."""

    @intrinsic
    def address(typingctx):
        def codegen(context, builder, signature, args):
            module = builder.module
            variable = module.globals.get(symbol)
            if variable is None:
                variable = ir.GlobalVariable(module, ir.IntType(64), symbol)
                variable.linkage = "external"
            return builder.ptrtoint(variable, ir.IntType(64))

        return types.int64(), codegen

    return address


# --- the plugin struct MuJoCo registers ---------------------------------------------------


def _plugin_members() -> list[str]:
    """The members of ``mjpPlugin`` in the order MuJoCo's shipped ``mjplugin.h``
    declares them (``mujoco.introspect`` describes no plugin struct)."""
    header = Path(mujoco.__file__).parent / "include" / "mujoco" / "mjplugin.h"
    try:
        text = header.read_text()
    except OSError as exc:
        raise ImportError(f"forearm-sim: cannot read MuJoCo's {header}: {exc}") from None
    body = re.search(r"struct mjpPlugin_ \{(.*?)\n\}", text, re.S)
    if body is None:
        raise ImportError(f"forearm-sim: no struct mjpPlugin_ in {header}")
    code = re.sub(r"//[^\n]*", "", body.group(1))
    return [f or v for f, v in re.findall(r"\(\s*\*\s*(\w+)\s*\)\s*\(|(\w+)\s*(?:\[\w*\])?;", code)]


_CALL = ctypes.c_void_p  # a function pointer
_PLUGIN_LAYOUT = [
    ("name", ctypes.c_char_p),
    ("nattribute", ctypes.c_int),
    ("attributes", ctypes.c_void_p),
    ("capabilityflags", ctypes.c_int),
    ("needstage", ctypes.c_int),
    *(
        (name, _CALL)
        for name in (
            "nstate nsensordata init destroy copy reset compute advance visualize "
            "actuator_act_dot sdf_distance sdf_gradient sdf_staticdistance sdf_attribute sdf_aabb"
        ).split()
    ),
]
if _plugin_members() != [name for name, _ in _PLUGIN_LAYOUT]:
    raise ImportError(
        f"forearm-sim: MuJoCo {mujoco.__version__}'s mjpPlugin has the members "
        f"{_plugin_members()}, forearm-sim registers {[n for n, _ in _PLUGIN_LAYOUT]}"
    )


class _MjpPlugin(ctypes.Structure):
    _fields_ = _PLUGIN_LAYOUT
