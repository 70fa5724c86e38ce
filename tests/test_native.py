"""The native callbacks' struct offsets: from MuJoCo's declarations, checked live."""

import ctypes

import mujoco
import pytest

from forearm_sim.coupling import native


def test_offsets_come_from_the_declarations_and_hold_the_bindings_values():
    off = native.find_offsets()
    model = mujoco.MjModel.from_xml_string(native._PROBE)
    data = mujoco.MjData(model)
    for name in native.MODEL_POINTERS:
        held = ctypes.c_void_p.from_address(model._address + off["m." + name]).value
        assert held == getattr(model, name).ctypes.data, name
    for name in native.DATA_POINTERS:
        held = ctypes.c_void_p.from_address(data._address + off["d." + name]).value
        assert held == getattr(data, name).ctypes.data, name
    for name in native.MODEL_SIZES:
        assert ctypes.c_int64.from_address(model._address + off["m." + name]).value == getattr(
            model, name
        )
    # Each offset is inside its struct, as ctypes lays the declared struct out.
    for key, o in off.items():
        struct = native._structure("mjModel" if key.startswith("m.") else "mjData")
        assert 0 <= o < ctypes.sizeof(struct), key
    assert ctypes.sizeof(native._structure("mjWarningStat")) == 8


def test_a_field_of_another_type_than_the_kernels_read_is_refused_naming_it(monkeypatch):
    monkeypatch.setitem(native.MODEL_POINTERS, "numeric_data", "int")
    with pytest.raises(ImportError, match=r"mjModel.numeric_data is declared .*mjtNum.*read int"):
        native.find_offsets()


def test_a_layout_that_does_not_match_the_bindings_is_refused(monkeypatch):
    field = native._field

    def shifted(struct, dotted):
        decl, o = field(struct, dotted)
        return decl, o + 8 if (struct, dotted) == ("mjData", "ten_length") else o

    monkeypatch.setattr(native, "_field", shifted)
    with pytest.raises(ImportError, match=r"layout of mjData.ten_length .* does not match"):
        native.find_offsets()
