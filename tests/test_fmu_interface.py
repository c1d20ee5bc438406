"""One spec, three views: the modelDescription.xml value references, the generated C
value-reference table and the Python evaluation of the CasADi functions agree."""

import re

import numpy as np
from hypothesis import given, settings, strategies as st

import fmu_helpers as H
from toolbox.fmi.build import generate_sources
from toolbox.fmi.interface import load_interface
from toolbox.fmi.reference import Simulator
from toolbox.fmi.table import variables_table
from toolbox.fmi.xml import base_units


def _c_cases(model):
    """value reference -> variable name from the generated model.c table ``vars``."""
    text = generate_sources(model, "2")["sources/model.c"]
    return {int(vr): name for vr, name in re.findall(r"\[(\d+)\] = \{.*?\}, /\* (\w+) \*/",
                                                      text)}


def test_xml_and_c_tables_name_the_same_value_references():
    for model in H.MODELS:
        iface = load_interface(model)
        cases = _c_cases(model)
        for fmi in ("2", "3"):
            md = H.model_description(model, fmi)
            xml = {v.valueReference: v.name for v in md.modelVariables
                   if v.causality != "independent"}
            assert xml == {v.vr: v.name for v in iface.variables}
            # every XML variable has an entry in the C table (time is entry 0)
            assert {vr: cases[vr] for vr in xml} == xml
            types = {v.name: v.type for v in md.modelVariables}
            for fv in iface.variables:
                expect = {"2": {"Real": "Real", "Integer": "Integer"},
                          "3": {"Real": "Float64", "Integer": "Int32"}}[fmi][fv.type]
                assert types[fv.name] == expect
            outs = [v.variable.name for v in md.outputs]
            assert outs == [v.name for v in iface.by_causality("output")]


@settings(max_examples=15, deadline=None)
@given(q=st.floats(-20, 20), v=st.floats(-5, 5), lines=st.integers(1, 5000),
       decoding=st.sampled_from([1, 2, 4]), gear=st.floats(0.1, 50),
       offset=st.floats(-1, 1), rounding=st.sampled_from([0, 1]))
def test_encoder_outputs_equal_the_casadi_evaluation(q, v, lines, decoding, gear, offset,
                                                     rounding):
    params = {"lines": lines, "decoding": decoding, "gear_ratio": gear, "offset": offset,
              "rounding": rounding, "cyclic_amplitude": 1e-3}
    y = H.run_slave("encoder", [[q, v]], 1e-3, params)[0]
    ref = Simulator("encoder", params, inputs=[q, v]).outputs([q, v])
    np.testing.assert_array_equal(y, ref)


@settings(max_examples=10, deadline=None)
@given(tau=st.lists(st.floats(-0.05, 0.05), min_size=3, max_size=3),
       g=st.floats(0, 20), b=st.floats(0, 1e-2))
def test_phantom_steps_equal_the_python_rk4_of_the_casadi_model(tau, g, b):
    params = {"g": g, "b2": b}
    u = np.tile(tau, (20, 1))
    y = H.run_slave("phantom_plant", u, 1e-3, params)
    ref = Simulator("phantom_plant", params).run(u, 1e-3)
    # same RK4, same CasADi expressions; only the compiler's evaluation order differs
    np.testing.assert_allclose(y, ref, rtol=1e-12, atol=1e-15)


def test_units_are_declared_with_si_base_units():
    assert base_units("N.m.s/rad") == {"kg": 1, "m": 2, "s": -1, "rad": -1}
    assert base_units("kg.m2") == {"kg": 1, "m": 2}
    assert base_units("m/s2") == {"m": 1, "s": -2}
    assert base_units("1/s") == {"s": -1}
    md = H.model_description("phantom_plant")
    assert {u.name for u in md.unitDefinitions} >= {"rad", "N.m", "kg.m2", "N.m.s/rad"}


def test_variables_table_lists_every_variable():
    for model in H.MODELS:
        table = variables_table(model)
        for fv in load_interface(model).variables:
            assert f"| `{fv.name}` | {fv.vr} | {fv.causality} |" in table
