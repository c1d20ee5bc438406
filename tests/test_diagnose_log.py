"""Log reading: canonical CSV, column maps, and clear errors with no partial output."""

import numpy as np
import pytest
import tomllib
from hypothesis import HealthCheck, event, given, settings
from hypothesis import strategies as st

from toolbox.cli import main
from toolbox.design import load_design, parse_design
from toolbox.diagnose.log import grid_residual, read_log, write_canonical_csv
from toolbox.io import toml_text
from toolbox.errors import DesignError, UserError

DELTA = 6.283185307179586e-4          # prr_example revolute resolution


def _good(n=400):
    t = np.arange(n) * 1e-3
    cols = {}
    for i, res in enumerate((1e-4, DELTA, DELTA)):
        q = np.floor(0.05 * np.sin(2 * np.pi * 1.3 * t + i) / res) * res
        cols[f"q{i + 1}"] = q
    return t, cols


def _write(tmp_path, t, cols, name="log.csv"):
    p = tmp_path / name
    write_canonical_csv(p, t, cols, {"design": "prr_example"})
    return p


def test_canonical_csv_roundtrip(tmp_path):
    t, cols = _good()
    log = read_log(_write(tmp_path, t, cols), load_design("prr_example"))
    assert log.metadata["design"] == "prr_example"
    assert np.array_equal(log.q[:, 1], cols["q2"])
    assert log.q_ref == {} and log.u == {}


@pytest.mark.parametrize("mutate,expected", [
    (lambda t, c: c.pop("q2"), "missing column 'q2'"),
    (lambda t, c: c["q3"].__setitem__(17, np.nan), "column 'q3', line 20"),
    (lambda t, c: c["q1"].__setitem__(5, np.inf), "expected a finite number"),
    (lambda t, c: t.__setitem__(30, t[29]), "duplicated time"),
    (lambda t, c: t.__setitem__(30, t[28]), "decreasing time"),
    (lambda t, c: c["q2"].__iadd__(0.37 * DELTA * np.sin(np.arange(len(t)))),
     "not on the quantization grid"),
])
def test_bad_logs_name_column_row_and_expectation(tmp_path, mutate, expected):
    t, cols = _good()
    mutate(t, cols)
    p = _write(tmp_path, t, cols)
    with pytest.raises(UserError, match=expected):
        read_log(p, load_design("prr_example"))


def test_sample_rate_must_match_the_design(tmp_path):
    t, cols = _good()
    p = _write(tmp_path, t * 2, cols)
    with pytest.raises(UserError, match="disagrees with the design's sampling.rate_hz"):
        read_log(p, load_design("prr_example"))
    p = _write(tmp_path, t * 1000, cols)
    with pytest.raises(UserError, match=r"median sample period 1 s .* \(is t in ms\? set "
                                        r"log.columns.t.unit = \"ms\"\)"):
        read_log(p, load_design("prr_example"))


def test_non_numeric_cell_names_line_and_column(tmp_path):
    p = tmp_path / "bad.csv"
    p.write_text("t,q1,q2,q3\n0,0,0,0\n0.001,0,abc,0\n")
    with pytest.raises(UserError, match=r"line 3, column 'q2': expected a number, found 'abc'"):
        read_log(p, load_design("prr_example"))


def test_cli_bad_log_exits_2_and_writes_nothing(tmp_path, capsys):
    t, cols = _good()
    t[50] = t[49]
    p = _write(tmp_path, t, cols)
    out = tmp_path / "out"
    assert main(["diagnose", str(p), "--design", "prr_example", "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert "duplicated time" in err and "Traceback" not in err
    assert not out.exists()
    assert not [x for x in tmp_path.iterdir() if x.name.startswith(".out")]


def test_mat_file_through_the_column_map():
    d = load_design("emps")
    log = read_log("data/emps/DATA_EMPS.mat", d)
    assert log.n_samples == 24841          # data/emps/SOURCE.md
    assert 0 in log.q_cmd and 0 in log.u
    # every qm lies on the 50 nm grid (SOURCE.md: max residual 4.7e-10 m = 0.01 count)
    assert grid_residual(log.q[:, 0], 5e-8) < 0.02


def _design_with_log(table):
    raw = tomllib.loads(toml_text({
        "design": {"name": "x"}, "robot": {"kinematics": "expressions",
                                           "expressions": {"x": "q1"}},
        "joints": [{"name": "q1", "type": "prismatic", "resolution_m": 1e-6}],
        "sampling": {"rate_hz": 1000.0}, "log": table}))
    return parse_design(raw, "mem.toml")


@pytest.mark.parametrize("table,key", [
    ({"format": "xlsx"}, "log.format"),
    ({"raw": "yes"}, "log.raw"),
    ({"columns": {"t": {"name": "t", "scale": 0}}, "format": "mat"}, "log.columns.t.scale"),
    ({"columns": {"speed": "v"}}, "log.columns.speed"),
    ({"start_s": 2.0, "stop_s": 1.0}, "log.stop_s"),
    ({"colour": 1}, "log.colour"),
])
def test_bad_log_table_is_a_design_error(tmp_path, table, key):
    d = _design_with_log(table)
    p = tmp_path / "l.csv"
    p.write_text("t,q1\n0,0\n")
    with pytest.raises(DesignError, match=key.replace(".", r"\.")):
        read_log(p, d)


def test_mat_without_column_map_is_refused(tmp_path):
    with pytest.raises(UserError, match="needs a column map"):
        read_log("data/emps/DATA_EMPS.mat", load_design("prr_example"))


@settings(max_examples=40, deadline=None)
@given(offset=st.floats(-0.5, 0.5), res=st.floats(1e-7, 1e-2),
       k=st.lists(st.integers(-10**6, 10**6), min_size=5, max_size=50))
def test_grid_residual_is_zero_on_any_offset_grid(offset, res, k):
    q = (np.array(k) + offset) * res
    # float rounding of (k + offset) * res / res: far below a millionth of a count
    assert grid_residual(q, res) < 1e-6


@settings(max_examples=40, deadline=None)
@given(st.dictionaries(st.from_regex(r"[a-z][a-z0-9_]{0,8}", fullmatch=True),
                       st.one_of(st.floats(allow_nan=False, allow_infinity=False),
                                 st.integers(-10**9, 10**9), st.text(max_size=10),
                                 st.booleans(), st.lists(st.floats(-1e3, 1e3), max_size=4)),
                       max_size=6))
def test_toml_writer_roundtrips(table):
    doc = {"a": table, "b": {"c": table}, "rows": [table, table] if table else []}
    doc = {k: v for k, v in doc.items() if v != []}
    back = tomllib.loads(toml_text(doc))
    assert back == doc


def test_column_of_a_joint_the_design_lacks(tmp_path):
    t, cols = _good()
    cols["q4"] = cols["q1"]
    with pytest.raises(UserError, match="column 'q4': design 'prr_example' has 3 joints"):
        read_log(_write(tmp_path, t, cols), load_design("prr_example"))


def _with_sensors(table):
    raw = tomllib.loads(open("designs/prr_example.toml").read())
    raw["sensors"] = table
    return parse_design(raw, "pair.toml")


def test_motor_sensor_and_logged_velocity_columns(tmp_path):
    from toolbox.diagnose.log import sensors

    t, cols = _good()
    cols["q2_motor"] = np.round(cols["q2"] / (DELTA / 4)) * (DELTA / 4)
    cols["v2"] = np.gradient(cols["q2"], t)
    d = _with_sensors({"q2_motor": {"resolution_rad": DELTA * 12.5, "gear_ratio": 50.0}})
    pair = sensors(d)
    assert pair.motor_resolution[::2] == (None, None)
    assert pair.motor_resolution[1] == pytest.approx(DELTA / 4, rel=1e-15)
    assert pair.gear_ratio == (None, 50.0, None)
    log = read_log(_write(tmp_path, t, cols), d)
    assert set(log.q_motor) == {1} and set(log.v) == {1}
    assert np.array_equal(log.q_motor[1], cols["q2_motor"])
    with pytest.raises(UserError, match=r"no \[sensors.q2_motor\] table"):
        read_log(_write(tmp_path, t, cols), load_design("prr_example"))


@pytest.mark.parametrize("table,key", [
    ({"q9_motor": {"resolution_rad": 1e-3, "gear_ratio": 2.0}}, "sensors.q9_motor"),
    ({"q2_motor": {"resolution_rad": 1e-3}}, "sensors.q2_motor.gear_ratio"),
    ({"q2_motor": {"resolution_rad": 1e-3, "gear_ratio": 0}}, "sensors.q2_motor.gear_ratio"),
    ({"q2_motor": {"resolution_rad": -1e-3, "gear_ratio": 2}}, "sensors.q2_motor.resolution"),
    ({"q2_motor": {"resolution_m": 1e-3, "gear_ratio": 2}}, "sensors.q2_motor.resolution_m"),
    ({"q2_motor": {"resolution_rad": 1e-3, "gear_ratio": 2, "ratio": 2}},
     "sensors.q2_motor.ratio"),
])
def test_bad_sensor_table_names_the_key(table, key):
    from toolbox.diagnose.log import sensors

    with pytest.raises(DesignError, match=key.replace(".", r"\.")):
        sensors(_with_sensors(table))


# ----------------------------------------------------------------------------- formats
def _prr(log_table, sensors=None):
    """prr_example with a [log] table (and optionally [sensors])."""
    raw = tomllib.loads(open("designs/prr_example.toml").read())
    raw["log"] = log_table
    if sensors:
        raw["sensors"] = sensors
    return parse_design(raw, "mapped.toml")


def _assert_same_log(log, t, cols):
    assert np.allclose(log.t, t, rtol=0, atol=1e-12)
    for i in range(3):
        assert np.allclose(log.q[:, i], cols[f"q{i + 1}"], rtol=1e-12, atol=1e-15)


def test_mat_matrix_columns_with_units_ms_deg_and_counts(tmp_path):
    import scipy.io

    t, cols = _good()
    counts = np.round(cols["q1"] / 1e-4)
    # one signal per column: t [ms], q1 [counts], q2 [deg], q3 [rad], as an instrument saves
    data = np.column_stack([t * 1e3, counts, np.degrees(cols["q2"]), cols["q3"]])
    scipy.io.savemat(tmp_path / "run.mat", {"data": data})
    d = _prr({"format": "mat", "columns": {
        "t": {"name": "data", "column": 1, "unit": "ms"},
        "q1": {"name": "data", "column": 2, "unit": "counts"},
        "q2": {"name": "data", "column": 3, "unit": "deg"},
        "q3": {"name": "data", "column": 4}}})
    _assert_same_log(read_log(tmp_path / "run.mat", d), t, cols)


def test_mat_struct_field_with_one_row_per_axis(tmp_path):
    import scipy.io

    t, cols = _good()
    axes = np.vstack([cols["q1"], cols["q2"], cols["q3"]])        # 3 x N, one row per axis
    scipy.io.savemat(tmp_path / "s.mat", {"rec": {"time": t[None, :], "pos": axes}})
    d = _prr({"format": "mat", "columns": {
        "t": "rec.time", "q1": {"name": "rec.pos", "row": 1},
        "q2": {"name": "rec.pos", "row": 2}, "q3": {"name": "rec.pos", "row": 3}}})
    _assert_same_log(read_log(tmp_path / "s.mat", d), t, cols)
    d = _prr({"format": "mat", "columns": {"t": "rec.time", "q1": "rec.pos",
                                           "q2": "rec.pos", "q3": "rec.pos"}})
    with pytest.raises(UserError, match=r"is a 3x400 matrix; choose a signal with column = "
                                        r"1\.\.400 .* or row = 1\.\.3"):
        read_log(tmp_path / "s.mat", d)


def _write_mat73(path, variables):
    """A MATLAB v7.3 file as MATLAB writes it: HDF5 with a 512-byte text header, arrays
    stored with their dimensions reversed, MATLAB_class attributes; dicts are structs."""
    import h5py

    with h5py.File(path, "w", userblock_size=512) as f:
        def put(group, name, value):
            if isinstance(value, dict):
                g = group.create_group(name)
                g.attrs["MATLAB_class"] = np.bytes_("struct")
                for k, v in value.items():
                    put(g, k, v)
                return
            arr = np.atleast_2d(np.asarray(value))
            ds = group.create_dataset(name, data=arr.T)
            cls = {"b": "logical", "c": "double"}.get(arr.dtype.kind, "double")
            ds.attrs["MATLAB_class"] = np.bytes_(cls)
        for k, v in variables.items():
            put(f, k, v)
    with open(path, "r+b") as fh:
        fh.write(b"MATLAB 7.3 MAT-file, Platform: GLNXA64, Created on: test HDF5 schema 1.00 .")


def test_mat_v73_matrix_and_struct(tmp_path):
    t, cols = _good()
    data = np.column_stack([t, cols["q1"], cols["q2"]])              # N x 3
    _write_mat73(tmp_path / "v73.mat", {"data": data, "s": {"q3": cols["q3"][:, None]}})
    d = _prr({"format": "mat", "columns": {
        "t": {"name": "data", "column": 1}, "q1": {"name": "data", "column": 2},
        "q2": {"name": "data", "column": 3}, "q3": "s.q3"}})
    _assert_same_log(read_log(tmp_path / "v73.mat", d), t, cols)
    _write_mat73(tmp_path / "b73.mat", {"data": data, "s": {"q3": cols["q3"] > 0}})
    with pytest.raises(UserError, match=r"b73.mat: variable 's.q3': holds logical"):
        read_log(tmp_path / "b73.mat", d)


def test_text_with_percent_comments_and_whitespace(tmp_path):
    t, cols = _good()
    lines = ["% exported by the rig controller", "% columns: time [s] then 3 joints",
             "# design: prr_example", "time  a  b  c"]
    lines += [f"{a!r}\t{b!r}  {c!r} {e!r}" for a, b, c, e in
              zip(*(x.tolist() for x in (t, cols["q1"], cols["q2"], cols["q3"])))]
    lines.insert(30, "% a comment in the middle is skipped")
    (tmp_path / "w.txt").write_text("\n".join(lines) + "\n")
    d = _prr({"format": "text", "columns": {"t": "time", "q1": "a", "q2": "b", "q3": "c"}})
    log = read_log(tmp_path / "w.txt", d)
    _assert_same_log(log, t, cols)
    assert log.metadata["design"] == "prr_example"
    # the comment lines are never the header: a bad cell is named by its file line
    lines[40] = lines[40].replace(lines[40].split()[2], "x7", 1)
    (tmp_path / "w.txt").write_text("\n".join(lines) + "\n")
    with pytest.raises(UserError, match=r"w.txt: line 41, column 'b': expected a number, "
                                        r"found 'x7'"):
        read_log(tmp_path / "w.txt", d)


def test_quoted_csv_cells(tmp_path):
    t, cols = _good()
    rows = ['"t","q1","q2","q3"'] + [",".join(f'"{x!r}"' for x in r) for r in zip(
        *(x.tolist() for x in (t, cols["q1"], cols["q2"], cols["q3"])))]
    (tmp_path / "quoted.csv").write_text("\n".join(rows) + "\n")
    _assert_same_log(read_log(tmp_path / "quoted.csv", load_design("prr_example")), t, cols)


def test_headerless_text_by_column_number_and_semicolons(tmp_path):
    t, cols = _good()
    rows = [f"{b!r};{a!r};{c!r};{e!r}" for a, b, c, e in
            zip(*(x.tolist() for x in (t, cols["q1"], cols["q2"], cols["q3"])))]
    (tmp_path / "h.csv").write_text("# no header\n" + "\n".join(rows) + "\n")
    d = _prr({"format": "text", "header": False, "columns": {
        "t": {"column": 2}, "q1": {"column": 1}, "q2": {"column": 3}, "q3": {"column": 4}}})
    _assert_same_log(read_log(tmp_path / "h.csv", d), t, cols)
    d = _prr({"format": "text", "columns": {"t": {"column": 2}, "q1": {"column": 9},
                                            "q2": {"column": 3}, "q3": {"column": 4}}})
    with pytest.raises(UserError, match=r"h.csv: column 9: the file has 4 columns"):
        read_log(tmp_path / "h.csv", d)


@pytest.mark.parametrize("per_line", [1, 4, 10])
def test_row_major_stream_of_samples(tmp_path, per_line):
    t, cols = _good()
    flat = np.column_stack([t, cols["q1"], cols["q2"], cols["q3"]]).ravel()
    pad = (-flat.size) % per_line
    assert pad == 0
    text = "\n".join(" ".join(repr(x) for x in flat[k:k + per_line].tolist())
                     for k in range(0, flat.size, per_line))
    (tmp_path / "s.txt").write_text("% stream: t q1 q2 q3 per sample\n" + text + "\n")
    d = _prr({"format": "text", "columns": {
        c: {"column": k + 1, "stride": 4} for k, c in enumerate(["t", "q1", "q2", "q3"])}})
    _assert_same_log(read_log(tmp_path / "s.txt", d), t, cols)


def test_row_major_stream_in_a_mat_vector(tmp_path):
    import scipy.io

    t, cols = _good()
    flat = np.column_stack([t, cols["q1"], cols["q2"], cols["q3"]]).ravel()
    scipy.io.savemat(tmp_path / "s.mat", {"stream": flat[None, :]})
    d = _prr({"format": "mat", "columns": {
        c: {"name": "stream", "column": k + 1, "stride": 4}
        for k, c in enumerate(["t", "q1", "q2", "q3"])}})
    _assert_same_log(read_log(tmp_path / "s.mat", d), t, cols)
    scipy.io.savemat(tmp_path / "s.mat", {"stream": flat[None, :-1]})
    with pytest.raises(UserError, match=r"1599 values are not whole samples of 4 values"):
        read_log(tmp_path / "s.mat", d)


def test_several_files_for_one_log(tmp_path):
    import scipy.io

    t, cols = _good()
    (tmp_path / "run1").mkdir()
    scipy.io.savemat(tmp_path / "run1" / "pos.mat", {"t": t, "q1": cols["q1"]})
    np.savetxt(tmp_path / "run1" / "q23.txt", np.column_stack([cols["q2"], cols["q3"]]),
               header="q2 q3", comments="")
    d = _prr({"format": "mat", "columns": {
        "t": "t", "q1": "q1", "q2": {"file": "q23.txt", "name": "q2"},
        "q3": {"file": "q23.txt", "column": 2}}})
    _assert_same_log(read_log(tmp_path / "run1" / "pos.mat", d), t, cols)
    np.savetxt(tmp_path / "run1" / "q23.txt", np.column_stack([cols["q2"], cols["q3"]])[:-3],
               header="q2 q3", comments="")
    with pytest.raises(UserError, match=r"column 'q2' has 397 samples but 't' has 400"):
        read_log(tmp_path / "run1" / "pos.mat", d)


def test_several_runs_must_match(tmp_path):
    from toolbox.diagnose.log import read_logs

    t, cols = _good()
    a = _write(tmp_path, t, cols, "a.csv")
    b = _write(tmp_path, t, dict(cols, q1_ref=cols["q1"]), "b.csv")
    assert len(read_logs([a, a], load_design("prr_example"))) == 2
    with pytest.raises(UserError, match=r"b.csv: columns \['q1_ref'\] are in one run"):
        read_logs([a, b], load_design("prr_example"))


def test_messages_print_plain_numbers(tmp_path):
    t, cols = _good()
    t[30] = t[29]
    with pytest.raises(UserError) as e:
        read_log(_write(tmp_path, t, cols), load_design("prr_example"))
    assert "np." not in str(e.value) and "duplicated time 0.029 s after 0.029 s" in str(e.value)


# ----------------------------------------------------------------------------- hostile
def test_sparse_mat_variable_is_read_not_looped_on(tmp_path):
    import scipy.io
    import scipy.sparse

    t, cols = _good()
    scipy.io.savemat(tmp_path / "sp.mat", {
        "t": t, "q1": scipy.sparse.csc_matrix(cols["q1"][:, None]),
        "rec": {"q2": scipy.sparse.csc_matrix(cols["q2"][None, :])}, "q3": cols["q3"]})
    d = _prr({"format": "mat", "columns": {"t": "t", "q1": "q1", "q2": "rec.q2", "q3": "q3"}})
    _assert_same_log(read_log(tmp_path / "sp.mat", d), t, cols)


def _mat_design():
    return _prr({"format": "mat", "columns": {"t": "t", "q1": "q1", "q2": "q2", "q3": "q3"}})


@pytest.mark.parametrize("damage", ["empty", "truncated", "flipped", "header_only"])
def test_damaged_mat_files_are_user_errors(tmp_path, damage):
    import scipy.io

    t, cols = _good(4000)
    p = tmp_path / "d.mat"
    scipy.io.savemat(p, dict(cols, t=t), do_compression=True)
    data = bytearray(p.read_bytes())
    if damage == "empty":
        data = b""
    elif damage == "truncated":
        data = data[:len(data) // 2]
    elif damage == "header_only":
        data = data[:128]
    else:
        rng = np.random.default_rng(5)
        for k in rng.integers(200, len(data), 40):
            data[k] ^= 0xFF
    p.write_bytes(bytes(data))
    with pytest.raises(UserError, match=r"d.mat: "):
        read_log(p, _mat_design())


@pytest.mark.parametrize("value,match", [
    (np.array([True, False] * 200), "holds logical"),
    (np.exp(1j * np.arange(400.0)), "holds complex"),
    (np.array(["abc"]), "is text"),
])
def test_bool_complex_and_text_mat_columns(tmp_path, value, match):
    import scipy.io

    t, cols = _good()
    scipy.io.savemat(tmp_path / "b.mat", dict(cols, t=t, q2=value))
    with pytest.raises(UserError, match=rf"variable 'q2': {match}"):
        read_log(tmp_path / "b.mat", _mat_design())


def test_a_scale_of_1e300(tmp_path):
    t, cols = _good()
    p = tmp_path / "x.txt"
    np.savetxt(p, np.column_stack([t, cols["q1"], cols["q2"], cols["q3"], t + 1e9]),
               header="t q1 q2 q3 big", comments="")
    d = _prr({"format": "text", "columns": {
        "t": "t", "q1": {"name": "q1", "scale": 1e300}, "q2": "q2", "q3": "q3"}})
    with pytest.raises(UserError, match=r"x.txt: column 'q1': values reach 4.99e\+298 m, "
                                        r"4.99e\+302 counts .* expected below 1e\+12"):
        read_log(p, d)
    d = _prr({"format": "text", "raw": False, "columns": {
        "t": "t", "q1": "q1", "q2": "q2", "q3": {"name": "big", "scale": 1e300}}})
    with pytest.raises(UserError, match=r"x.txt: column 'q3' \('big'\), line 2: the file's "
                                        r"value 1000000000 times scale 1e\+300 is not a "
                                        r"finite number"):
        read_log(p, d)


def test_short_log_fails_early_with_the_minimum(tmp_path):
    t, cols = _good(16)
    with pytest.raises(UserError, match=r"16 samples; expected at least 200"):
        read_log(_write(tmp_path, t, cols), load_design("prr_example"))


def test_huge_log_is_refused_before_parsing(tmp_path):
    import tracemalloc

    p = tmp_path / "huge.csv"
    with open(p, "wb") as fh:
        fh.write(b"t,q1,q2,q3\n")
        fh.write(b"0,0,0,0\n" * 10**7)
    tracemalloc.start()
    try:
        with pytest.raises(UserError, match=r"huge.csv: more than 1010000 lines"):
            read_log(p, load_design("prr_example"))
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert peak < 20e6                      # bytes: chunks of 1 MB, nothing of the log's size


@pytest.mark.parametrize("payload", ["\ufefft,q1".encode("utf-16"), b"\x00\x01\x02binary"])
def test_utf16_or_binary_text_is_refused(tmp_path, payload):
    p = tmp_path / "u.csv"
    p.write_bytes(payload)
    with pytest.raises(UserError, match=r"u.csv: the file is UTF-16 or binary"):
        read_log(p, load_design("prr_example"))


def test_directory_as_log(tmp_path):
    with pytest.raises(UserError, match=r"is a directory; expected a log file"):
        read_log(tmp_path, load_design("prr_example"))


def test_prismatic_position_in_mm_against_a_micrometre_design(tmp_path):
    t = np.arange(400) * 1e-3
    q_m = np.round(0.02 * np.sin(2 * np.pi * 2 * t) / 1e-6) * 1e-6      # on the 1 um grid
    p = tmp_path / "mm.csv"
    write_canonical_csv(p, t, {"q1": q_m * 1e3})                        # logged in mm
    with pytest.raises(UserError, match=r"every position step is a multiple of 1000 counts"):
        read_log(p, _design_with_log({}))
    write_canonical_csv(p, t, {"q1": q_m})
    assert read_log(p, _design_with_log({})).n_samples == 400


def _emps_with(columns):
    raw = tomllib.loads(open("designs/emps.toml").read())
    raw["log"]["columns"].update(columns)
    return parse_design(raw, "emps_variant.toml")


@pytest.mark.parametrize("u1,match", [
    ({"name": "vir"}, r"column 'u1' is 0.0284\d times the effort the design's \[controller\]"),
    ({"name": "vir", "scale": -35.1507}, r"column 'u1' has the opposite sign of the effort"),
])
def test_effort_in_volts_or_sign_flipped_against_the_controller(u1, match):
    with pytest.raises(UserError, match=match):
        read_log("data/emps/DATA_EMPS.mat", _emps_with({"u1": u1}))


def test_reference_in_other_units_than_the_position(tmp_path):
    t, cols = _good()
    cols["q2_ref"] = np.degrees(cols["q2"])
    with pytest.raises(UserError, match=r"column 'q2_ref' is 57.3 times q2"):
        read_log(_write(tmp_path, t, cols), load_design("prr_example"))


# ----------------------------------------------------------------------------- fuzz
_TOKENS = ["nan", "inf", "-inf", "abc", "", "1e999", "True", "1+2j", "0x10", "--1", "1,5",
           "\u00e9", "1e-320", "-0", "1e308", "\x00"]
_KINDS = ["canonical", "text", "headerless", "stream", "mat", "mat_struct", "mat_sparse",
          "mat73"]


def _fuzz_design(kind, scale, unit):
    q1 = {"name": "q1"} if kind in ("text", "mat", "mat_sparse", "mat73") else \
        {"name": "s.q1"}
    if kind == "headerless":
        q1 = {"column": 2}
    if kind == "stream":
        q1 = {"column": 2, "stride": 2}
    t = {k: v for k, v in q1.items() if k != "name"} if kind in ("headerless", "stream") \
        else {"name": q1["name"].replace("q1", "t")}
    if kind in ("headerless", "stream"):
        t["column"] = 1
    q1 = dict(q1, scale=scale, unit=unit)
    fmt = {"text": "text", "headerless": "text", "stream": "text"}.get(kind, "mat")
    table = {} if kind == "canonical" else {"format": fmt, "columns": {"t": t, "q1": q1}}
    if kind == "headerless":
        table["header"] = False
    return _design_with_log(table)


def _fuzz_file(path, kind, t, q, bad_cells):
    import scipy.io

    if kind in ("canonical", "text", "headerless", "stream"):
        cells = [[repr(a), repr(b)] for a, b in zip(t.tolist(), q.tolist())]
        for row, col, token in bad_cells:
            if cells:
                cells[row % len(cells)][col % 2] = token
        sep = "," if kind == "canonical" else " "
        lines = ["# design: x", "% comment"]
        if kind in ("canonical", "text"):
            lines.append(sep.join(["t", "q1"]))
        if kind == "stream":
            flat = [c for row in cells for c in row]
            lines += [" ".join(flat[k:k + 3]) for k in range(0, len(flat), 3)]
        else:
            lines += [sep.join(row) for row in cells]
        path.write_text("\n".join(lines) + "\n", encoding="utf-8")
        return
    arrays = {"t": t, "q1": q}
    for row, col, token in bad_cells:
        name = ("t", "q1")[col % 2]
        if token == "True":
            arrays[name] = arrays[name] > 0
        elif token == "1+2j":
            arrays[name] = arrays[name] * 1j
        elif token in ("nan", "inf", "-inf", "1e308") and arrays[name].size and \
                arrays[name].dtype.kind == "f":
            a = arrays[name].astype(float)
            a[row % a.size] = float(token)
            arrays[name] = a
    if kind == "mat73":
        _write_mat73(path, arrays)
    elif kind == "mat_sparse":
        import scipy.sparse

        q1 = arrays["q1"]
        if q1.ndim == 1 and q1.dtype.kind == "f" and q1.size:
            q1 = scipy.sparse.csc_matrix(q1[:, None])
        scipy.io.savemat(path, dict(arrays, q1=q1))
    else:
        scipy.io.savemat(path, {"s": arrays} if kind == "mat_struct" else arrays,
                         do_compression=bool(len(bad_cells) % 2))


@settings(max_examples=1000, deadline=None, database=None,
          suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])
@given(clean=st.booleans(), kind=st.sampled_from(_KINDS), n=st.integers(0, 320),
       seed=st.integers(0, 2**16),
       grid=st.booleans(), rate=st.sampled_from([1000.0, 1000.0, 999.0, 500.0, 1e6]),
       bad_cells=st.lists(st.tuples(st.integers(0, 400), st.integers(0, 1),
                                    st.sampled_from(_TOKENS)), max_size=2),
       scale=st.sampled_from([1.0, 1.0, -1.0, 1e3, 1e-3, 1e300, 1e-300]),
       unit=st.sampled_from(["m", "mm", "um", "counts"]),
       damage=st.one_of(st.none(), st.tuples(st.sampled_from(["cut", "flip"]),
                                              st.floats(0, 1))))
def test_fuzz_read_log_gives_a_log_or_one_line_naming_the_file(
        fuzz_dir, clean, kind, n, seed, grid, rate, bad_cells, scale, unit, damage):
    """Half of the cases are well-formed files (read unless the scale is absurd), half are
    damaged: cells, bytes, lengths, rates, grids."""
    import signal

    if clean:
        n, grid, rate, bad_cells, damage = max(n, 200), True, 1000.0, [], None

    rng = np.random.default_rng(seed)
    t = np.arange(n) / rate + rng.uniform(0, 5)
    q = 0.01 * np.sin(2 * np.pi * rng.uniform(0.2, 3) * t) + rng.normal(0, 1e-5, n)
    if grid:
        q = np.round(q / 1e-6) * 1e-6
    if unit == "counts":
        q = np.round(q / 1e-6)
    q = q / scale * {"m": 1, "mm": 1e3, "um": 1e6, "counts": 1}[unit]
    path = fuzz_dir / ("log.mat" if kind.startswith("mat") else "log.csv")
    _fuzz_file(path, kind, t, q, bad_cells)
    if damage is not None:
        data = bytearray(path.read_bytes())
        k = int(damage[1] * len(data))
        if damage[0] == "cut":
            data = data[:k]
        elif data:
            data[min(k, len(data) - 1)] ^= 0x5A
        path.write_bytes(bytes(data))
    design = _fuzz_design(kind, scale, unit)

    def hang(*_):
        raise TimeoutError(f"read_log took more than 20 s on {kind}")
    old = signal.signal(signal.SIGALRM, hang)
    signal.alarm(20)
    try:
        log = read_log(path, design)
    except (UserError, DesignError) as exc:
        msg = str(exc)
        assert "\n" not in msg and msg.strip(), msg
        assert str(path) in msg or "mem.toml" in msg, msg
        assert "np.float" not in msg and "Traceback" not in msg, msg
        event(f"refused: {type(exc).__name__}{' (clean)' if clean else ''}")
        if clean:
            event(msg.split(": ", 1)[1][:50])
        return
    finally:
        signal.alarm(0)
        signal.signal(signal.SIGALRM, old)
    event(f"read: {kind}")
    assert log.n_samples >= 200 and np.all(np.diff(log.t) > 0)
    assert np.all(np.isfinite(log.q)) and log.q.shape == (log.n_samples, 1)


@pytest.fixture(scope="module")
def fuzz_dir(tmp_path_factory):
    return tmp_path_factory.mktemp("fuzz")


# ----------------------------------------------------------------------------- command
def _statistics_log(path, seed, joints=3):
    """A positions-only log (statistics replay, the fastest mode) on prr_example's
    resolutions."""
    rng = np.random.default_rng(seed)
    t = np.arange(2000) * 1e-3
    cols = {}
    for i, res in enumerate((1e-4, DELTA, DELTA)[:joints]):
        q = 0.05 * np.sin(2 * np.pi * rng.uniform(0.5, 2) * t + i)
        cols[f"q{i + 1}"] = np.round(q / res) * res
    write_canonical_csv(path, t, cols)
    return path


def test_cli_a_design_without_robot_and_several_runs_where_the_mode_takes_one(tmp_path,
                                                                           capsys):
    import json

    (tmp_path / "bare.toml").write_text(toml_text({
        "design": {"name": "bare"}, "sampling": {"rate_hz": 1000.0},
        "joints": [{"name": "slide", "type": "prismatic", "resolution_m": 1e-4}]}))
    a = _statistics_log(tmp_path / "a.csv", 1, joints=1)
    b = _statistics_log(tmp_path / "b.csv", 2, joints=1)
    out = tmp_path / "out"
    # a design without [robot] diagnoses one run
    assert main(["diagnose", str(a), "--design", str(tmp_path / "bare.toml"),
                 "--out", str(out)]) == 0
    r = json.loads((out / "diagnosis.json").read_text())
    assert r["log"] == [str(a)] and r["design"] == "bare"
    # an ideal quantizer (rounded positions) on a smooth motion: nothing to name
    assert r["cause"] == "none" and r["causes"] == [], r["evidence"]
    capsys.readouterr()
    # the statistics mode (no reference, no effort) takes one run: two are refused in one line
    assert main(["diagnose", str(a), str(b), "--design", str(tmp_path / "bare.toml"),
                 "--out", str(tmp_path / "two")]) == 2
    err = capsys.readouterr().err
    assert "b.csv" in err and "'statistics' takes one log" in err and err.count("\n") == 1
    assert not (tmp_path / "two").exists()


def test_cli_runs_with_different_columns_exit_2_before_fitting(tmp_path, capsys):
    a = _statistics_log(tmp_path / "a.csv", 1)
    t, cols = _good(2000)
    b = _write(tmp_path, t, dict(cols, u1=np.zeros(2000)), "b.csv")
    out = tmp_path / "out"
    assert main(["diagnose", str(a), str(b), "--design", "prr_example", "--out",
                 str(out)]) == 2
    err = capsys.readouterr().err
    assert "b.csv: columns ['u1'] are in one run but not in" in err
    assert err.count("\n") == 1 and not out.exists()


@pytest.mark.parametrize("content,match", [
    (b"t,q1\n" + b"0," * (5 << 20) + b"0\n", r"a line longer than 8388608 bytes"),
    (b"t " + b"q " * 300 + b"\n" + (b"0 " * 301 + b"\n") * 140000, r"301 values per line "
     r"over 140001 lines; a log file holds at most 40000000"),
])
def test_wide_or_long_lines_are_refused_before_parsing(tmp_path, content, match):
    p = tmp_path / "wide.txt"
    p.write_bytes(content)
    with pytest.raises(UserError, match=match):
        read_log(p, load_design("prr_example"))


def test_every_log_table_in_the_docs_is_valid():
    """The worked examples of docs/diagnosis.md ("Logs") use keys the reader accepts."""
    import re

    from toolbox.diagnose.log import log_table, parse_diagnosis_design, sensors

    text = open("docs/diagnosis.md").read()
    section = text[text.index("## Logs"):text.index("## Replay modes")]
    blocks = re.findall(r"```toml\n(.*?)```", section, re.S)
    assert len(blocks) >= 8
    rev = [{"name": f"j{i}", "type": "revolute", "resolution_rad": 1e-4} for i in range(7)]
    pri = [{"name": "x", "type": "prismatic", "resolution_m": 1e-6}]
    for block in blocks:
        table = tomllib.loads(block)
        ok = []
        for joints in (rev, pri):
            raw = {"design": {"name": "doc"}, "sampling": {"rate_hz": 1000.0},
                   "joints": joints, **table}
            if "log" in table and any(k.endswith("_motor") for k in table["log"]["columns"]):
                raw["sensors"] = {"q1_motor": {"resolution_rad": 1e-3, "gear_ratio": 10.0}}
            try:
                d = parse_diagnosis_design(tomllib.loads(toml_text(raw)), "doc.toml")
                log_table(d), sensors(d)
                ok.append(True)
            except DesignError:
                ok.append(False)
        assert any(ok), block


def test_rerun_replaces_the_whole_output_set(tmp_path, monkeypatch):
    """A diagnosis folder holds one run's files: stale figures and FMUs of an earlier run
    go, other files stay, and diagnosis.json (the completeness mark) is moved last."""
    from pathlib import Path
    from types import SimpleNamespace

    from toolbox.diagnose.report import _move_into_place

    out, work = tmp_path / "out", tmp_path / "work"
    for rel in ("diagnosis.json", "report.html", "figures/old.png", "fmus/old.fmu",
                "notes.txt"):
        (out / rel).parent.mkdir(parents=True, exist_ok=True)
        (out / rel).write_text("old")
    for rel in ("diagnosis.json", "report.html", "figures/new.png"):
        (work / rel).parent.mkdir(parents=True, exist_ok=True)
        (work / rel).write_text("new")
    order = []
    real = Path.replace
    seen = SimpleNamespace(json_first_gone=None)

    def spy(self, target):
        if seen.json_first_gone is None:
            seen.json_first_gone = not (out / "diagnosis.json").exists()
        order.append(Path(target).name)
        return real(self, target)
    monkeypatch.setattr(Path, "replace", spy)
    _move_into_place(work, out)
    monkeypatch.undo()
    assert seen.json_first_gone and order[-1] == "diagnosis.json"
    files = sorted(str(p.relative_to(out)) for p in out.rglob("*") if p.is_file())
    assert files == ["diagnosis.json", "figures/new.png", "notes.txt", "report.html"]
    assert (out / "report.html").read_text() == "new"


def test_huge_mat_variable_is_refused_from_its_header(tmp_path):
    import tracemalloc

    import scipy.io

    p = tmp_path / "huge.mat"
    scipy.io.savemat(p, {"t": np.zeros(10**7), "q1": np.zeros(10**7), "q2": np.zeros(3),
                         "q3": np.zeros(3)}, do_compression=True)
    tracemalloc.start()
    try:
        with pytest.raises(UserError, match=r"huge.mat: variable 'q1': is 1x10000000; a log "
                                            r"holds at most 1000000 values per signal"):
            read_log(p, _mat_design())
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert peak < 20e6            # bytes: the 80 MB variables are never loaded


def test_mat_decompression_bomb_is_refused_while_counting(tmp_path, monkeypatch):
    """A compressed variable that inflates beyond the limit is refused in 64 kB steps
    (the limit lowered to 8 MB here, so that the bomb is quick to build)."""
    import struct
    import tracemalloc
    import zlib

    from toolbox.diagnose import logfiles

    monkeypatch.setattr(logfiles, "_MAX_VARIABLE_BYTES", 8 << 20)
    n = 2_000_000
    # a miMATRIX of 1 x n doubles, all zero: tiny compressed, 16 MB inflated
    name = b"q1"
    body = struct.pack("<II", 6, 8) + struct.pack("<II", 6, 0) + struct.pack("<II", 5, 8) + \
        struct.pack("<ii", 1, n) + struct.pack("<HH", 1, len(name)) + name + b"\0\0" + \
        struct.pack("<II", 9, 8 * n)
    z = zlib.compressobj()
    blob = z.compress(struct.pack("<II", 14, len(body) + 8 * n) + body)
    zero = bytes(1 << 20)
    for _ in range(8 * n // len(zero) + 1):
        blob += z.compress(zero)
    blob += z.flush()
    header = b"MATLAB 5.0 MAT-file, test".ljust(124) + struct.pack("<H", 0x0100) + b"IM"
    p = tmp_path / "bomb.mat"
    p.write_bytes(header + struct.pack("<II", 15, len(blob)) + blob)
    import scipy.io  # noqa: F401  (imported before measuring: its import is not the log)

    tracemalloc.start()
    try:
        with pytest.raises(UserError, match=r"bomb.mat: variable 1 inflates to more than"):
            read_log(p, _mat_design())
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert peak < 6e6             # bytes: what was inflated (8 MB) is counted, not held


def test_damaged_sparse_mat_variable_is_refused_not_a_crash(tmp_path):
    """Row indices out of range in a sparse variable: scipy would read past its buffers
    when converting it; the structure is checked first."""
    import scipy.io
    import scipy.sparse

    t, cols = _good()
    q1 = cols["q1"] + 1.0                      # no zeros: every row index is stored
    p = tmp_path / "sp.mat"
    scipy.io.savemat(p, dict(cols, t=t, q1=scipy.sparse.csc_matrix(q1[:, None])))
    data = bytearray(p.read_bytes())
    rows = np.arange(400, dtype="<i4").tobytes()
    at = bytes(data).find(rows)
    assert at > 0
    data[at + 40:at + 44] = np.array([2**30], dtype="<i4").tobytes()   # row 10 -> 2^30
    p.write_bytes(bytes(data))
    d = _prr({"format": "mat", "raw": False,
              "columns": {"t": "t", "q1": "q1", "q2": "q2", "q3": "q3"}})
    with pytest.raises(UserError, match=r"sp.mat: variable 'q1': a damaged sparse matrix"):
        read_log(p, d)


def test_mat_v4_file(tmp_path):
    import scipy.io

    t, cols = _good()
    scipy.io.savemat(tmp_path / "v4.mat", dict(cols, t=t), format="4")
    _assert_same_log(read_log(tmp_path / "v4.mat", _mat_design()), t, cols)


@pytest.mark.parametrize("mode,caption", [
    ("input", "Logged position and the nominal and extended models driven by the logged "
              "effort"),
    ("free_response", "Logged free swing and the fitted nominal and extended models"),
])
def test_position_replay_caption_names_the_replay(tmp_path, mode, caption):
    from types import SimpleNamespace

    from toolbox.diagnose.report import _figures

    t = np.arange(300) * 1e-3
    q = np.sin(t)
    diag = SimpleNamespace(mode=mode, cause="none", tests={}, tests_after={},
                           plots={"t": t, "measured_q": q, "nominal_q": q, "free": True,
                                  "delta": 1e-3})
    (_, text), = _figures(diag, tmp_path)
    assert text.startswith(caption)


def _iso_rows(t, cols, start, empty_first=False):
    """Servo-telemetry style rows: ISO 8601 stamps, the positions; the first row may have
    only its stamp (a bus logger's row before the first reply)."""
    from datetime import timedelta
    rows = ["timestamp,pos a,pos b,pos c"]
    for k, tk in enumerate(t.tolist()):
        stamp = (start + timedelta(microseconds=round(tk * 1e6))).isoformat()
        vals = [repr(float(cols[f"q{i + 1}"][k])) for i in range(3)]
        if empty_first and k == 0:
            vals = ["", "", ""]
        rows.append(",".join([stamp.replace("+00:00", "Z")] + vals))
    return "\n".join(rows) + "\n"


@pytest.mark.parametrize("zone", ["utc", "offset", "naive"])
def test_iso8601_time_column(tmp_path, zone):
    from datetime import datetime, timedelta, timezone
    t, cols = _good()
    tz = {"utc": timezone.utc, "offset": timezone(timedelta(hours=2)), "naive": None}[zone]
    start = datetime(2025, 11, 9, 9, 27, 3, 748000, tzinfo=tz)
    (tmp_path / "tele.csv").write_text(_iso_rows(t, cols, start))
    d = _prr({"format": "csv_mapped", "columns": {
        "t": {"name": "timestamp", "unit": "iso8601"},
        "q1": "pos a", "q2": "pos b", "q3": "pos c"}})
    log = read_log(tmp_path / "tele.csv", d)
    # seconds after the first stamp, to the microsecond of the text
    _assert_same_log(log, t - t[0], cols)
    assert log.metadata["t0_timestamp"].startswith("2025-11-09T09:27:03.748")


def test_empty_cells_are_named_or_skipped(tmp_path):
    from datetime import datetime, timezone
    t, cols = _good()
    start = datetime(2025, 11, 9, 9, 27, 3, tzinfo=timezone.utc)
    (tmp_path / "tele.csv").write_text(_iso_rows(t, cols, start, empty_first=True))
    columns = {"t": {"name": "timestamp", "unit": "iso8601"},
               "q1": "pos a", "q2": "pos b", "q3": "pos c"}
    d = _prr({"format": "csv_mapped", "columns": columns})
    with pytest.raises(UserError, match=r"tele.csv: column 'q1' \('pos a'\), line 2: empty "
                                        r"cell \(1 in this column\); expected a value, or "
                                        r"log.empty = \"skip\""):
        read_log(tmp_path / "tele.csv", d)
    d = _prr({"format": "csv_mapped", "empty": "skip", "columns": columns})
    log = read_log(tmp_path / "tele.csv", d)
    assert log.n_samples == len(t) - 1
    keep = {c: v[1:] for c, v in cols.items()}
    _assert_same_log(log, t[1:] - t[0], keep)
    assert log.metadata["empty_samples_skipped"] == "1"


@pytest.mark.parametrize("cell, match", [
    ("09/11/2025 09:27", r"line 5, column 'timestamp': expected an ISO 8601 date-time "
                         r"\(2025-11-09T09:27:03.748Z\), found '09/11/2025 09:27'"),
    ("", r"column 't' \('timestamp'\), line 5: empty cell"),
])
def test_bad_date_cells_are_named(tmp_path, cell, match):
    from datetime import datetime, timezone
    t, cols = _good()
    text = _iso_rows(t, cols, datetime(2025, 1, 1, tzinfo=timezone.utc)).splitlines()
    text[4] = ",".join([cell] + text[4].split(",")[1:])
    (tmp_path / "tele.csv").write_text("\n".join(text) + "\n")
    d = _prr({"format": "csv_mapped", "columns": {
        "t": {"name": "timestamp", "unit": "iso8601"},
        "q1": "pos a", "q2": "pos b", "q3": "pos c"}})
    with pytest.raises(UserError, match=match):
        read_log(tmp_path / "tele.csv", d)


def test_iso8601_is_only_for_text_time():
    from toolbox.diagnose.log import log_table
    with pytest.raises(DesignError, match=r"log.columns.q1.unit"):
        log_table(_prr({"format": "csv_mapped", "columns": {
            "t": "time", "q1": {"name": "a", "unit": "iso8601"}, "q2": "b", "q3": "c"}}))
    with pytest.raises(DesignError, match=r"log.empty: expected one of \['error', 'skip'\]"):
        log_table(_prr({"format": "csv_mapped", "empty": "drop", "columns": {
            "t": "time", "q1": "a", "q2": "b", "q3": "c"}}))
