"""The C parser (io/fastcsv, pyarrow) against the row-by-row reader (io/csvfile): on any file
where it answers, the same columns, line numbers, values (to the byte) and errors."""

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from arraycal.errors import InputError
from arraycal.io import csvfile, fastcsv
from arraycal.io.passdir import read_pass, write_pass
from arraycal.simulate import simulate

from .conftest import scenario


def outcome(func):
    try:
        r = func()
    except InputError as err:
        return "error", str(err)
    if isinstance(r, tuple):  # codes
        keys, codes = r
        return "codes", [keys[c] for c in codes]
    return "value", r.tobytes() if r.dtype.kind == "f" else list(r)


def describe(t):
    out = {"names": list(t.columns), "lines": [int(k) for k in t.lines]}
    for n in t.columns:
        out[n] = [outcome(lambda n=n: t.number(n)), outcome(lambda n=n: t.codes(n))]
        out[n].append(outcome(lambda n=n: t.text(n)))
    return out


def same_as_exact(path, text=()):
    """Assert that the fast reader, if it answers, agrees with the exact one, from the bytes
    in memory and from the file (``FileText``: counted 5 bytes at a time, its head 64 bytes
    or the whole file); return whether it answered from memory."""
    fast = fastcsv.fast_table(path, path.read_bytes(), text)
    n = path.stat().st_size
    streamed = [fastcsv.fast_table(path, fastcsv.FileText(path, 0, n), text)]
    with pytest.MonkeyPatch.context() as m:
        m.setattr(fastcsv.FileText, "CHUNK", 5)
        m.setattr(fastcsv.FileText, "HEAD", 64)
        streamed.append(fastcsv.fast_table(path, fastcsv.FileText(path, 0, n), text))
    for t in (fast, *streamed):
        if t is not None:
            assert describe(t) == describe(csvfile.exact_table(path))
    if fast is not None and b"\n\n" not in path.read_bytes().replace(b"\r\n", b"\n"):
        assert streamed[0] is not None  # what it takes from memory it takes from the file
    return fast is not None


CELLS = [
    *("1", "2.5", "-3e2", " 4 ", "1.", ".5", "+1", "-0", "1e999", "4.9e-324", "00012"),
    *("nan", "inf", "-Infinity", "NaN", "nan(1)", "1_0", "0x1", "1e", "\t5", "\u00a07", "١"),
    *("", " ", "a", "A001", "é", "#", "# c", "\ufeff1", "1\r"),
    *('"1"', '"a,b"', '" a"', '"a""b"', 'a"b', '"a"b', '""', '"', '"a\nb"', '"1\r\n2"', '"x'),
]
number = st.floats(allow_nan=False, allow_infinity=False).map(repr)
cell = st.one_of(number, number, st.sampled_from(CELLS))


@st.composite
def csv_files(draw):
    ncol = draw(st.integers(1, 4))
    names = [f"c{i}" for i in range(ncol)]
    lines = draw(
        st.lists(st.sampled_from(["# comment", "#a,b", "", "  ", '# "q', ","]), max_size=2)
    )
    lines.append(",".join(names))
    for _ in range(draw(st.integers(1, 6))):
        if draw(st.integers(0, 12)) == 0:  # blank, comma-only or comment lines among the data
            lines.append(draw(st.sampled_from(["", " ", ",", "# trailing", ",,,"])))
            continue
        k = ncol + draw(st.sampled_from([0] * 18 + [-1, 1]))  # now and then a ragged row
        lines.append(",".join(draw(st.lists(cell, min_size=k, max_size=k))))
    newline = draw(st.sampled_from(["\n", "\r\n"]))
    end = draw(st.sampled_from(["", newline, newline * 2]))
    raw = (newline.join(lines) + end).encode()
    if draw(st.integers(0, 20)) == 0:  # a byte that is not UTF-8
        k = draw(st.integers(0, len(raw)))
        raw = raw[:k] + b"\xff" + raw[k:]
    hint = tuple(n for n in names if draw(st.booleans()))
    return raw, hint


@settings(
    max_examples=400, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(f=csv_files())
def test_fast_reader_agrees_with_the_exact_one(tmp_path, f):
    raw, hint = f
    path = tmp_path / "t.csv"
    path.write_bytes(raw)
    same_as_exact(path, hint)


EDGES = {
    "plain": "a,b\n1,2\n3,4\n",
    "comments and blank lines before the header": "# made by x\n\n# y, z\na,b\n1,2\n",
    "CRLF": "# c\r\na,b\r\n1,2\r\n3,4\r\n",
    "blank lines among the data": "a,b\n1,2\n\n3,4\n\n",
    "blank CRLF lines": "a,b\r\n1,2\r\n\r\n3,4\r\n\r\n",
    "no final newline": "a,b\n1,2\n3,4",
    "quoted fields": 'id,x\n"A1",1.5\n"B,2","2"\n',
    "quoted header": '"id","x"\n"A1",1.5\n',
    "whitespace around cells": "id , x\n A1 , 1.5 \nA1,  2\n",
    "text ids that look like numbers": "id,x\n007,1\n7,2\n",
    "NaN and inf text": "x,y\n1,nan\n2,-inf\n3,Infinity\n",
    "unknown columns": "x,note,y\n1,hello,2\n3,4,5\n",
}
FAIL = {
    "ragged row": "a,b\n1,2\n3\n",
    "a trailing comment line": "a,b\n1,2\n# end\n",
    "not a number": "a,b\n1,2\n3,x\n",
    "empty cell": "id,x\nA,1\n,2\n",
    "quoted newline": 'id,x\n"A\nB",1\n',
    "lone carriage returns": "a,b\r1,2\r",
}


@pytest.mark.parametrize("name", list(EDGES) + list(FAIL))
def test_edge_cases(tmp_path, name):
    path = tmp_path / "t.csv"
    path.write_bytes((EDGES | FAIL)[name].encode())
    answered = same_as_exact(path, ("id",))
    if name in EDGES:  # the C parser takes the common cases itself
        assert answered or name == "NaN and inf text"


def test_a_large_file_is_read_once_unless_it_holds_what_the_parse_must_know(tmp_path, monkeypatch):
    # from the file (``FileText``): a plain file is parsed with no search of its own before;
    # one with a quote, a carriage return or a NUL after its header is searched and read as
    # the search says (the exact reader's values, or no fast answer)
    searched = []
    chunks = fastcsv.FileText._chunks
    monkeypatch.setattr(fastcsv.FileText, "_chunks", lambda t: searched.append(1) or chunks(t))
    path = tmp_path / "t.csv"
    for body, passes in (("1,2\n3,4\n", 0), ('"1",2\n3,4\n', 1), ("1,2\r\n3,4\r\n", 1)):
        path.write_text('# "a comment"\na,b\n' + body, newline="")
        searched.clear()
        t = fastcsv.fast_table(path, fastcsv.FileText(path, 0, path.stat().st_size))
        assert (len(searched) > 0) == bool(passes)
        assert describe(t) == describe(csvfile.exact_table(path))
    path.write_bytes(b"a,b\n1,2\n3,\x004\n")
    assert fastcsv.fast_table(path, fastcsv.FileText(path, 0, path.stat().st_size)) is None


def test_bad_value_is_located_by_the_exact_reader(tmp_path):
    """A bad cell deep in a large file: the message names its line and column."""
    rows = [f"{k * 0.2!r},A{k % 3},1.5,2.5,3.5" for k in range(20_000)]
    rows[12_345] = rows[12_345].replace("2.5", "2,5")
    path = tmp_path / "s.csv"
    path.write_text("# c\ntime_s,sensor_id,bx_nT,by_nT,bz_nT\n" + "\n".join(rows) + "\n")
    with pytest.raises(InputError, match="line 12348: 6 fields, header has 5"):
        csvfile.read_table(path)
    rows[12_345] = rows[12_345].replace("2,5", "2.5x")
    path.write_text("# c\ntime_s,sensor_id,bx_nT,by_nT,bz_nT\n" + "\n".join(rows) + "\n")
    with pytest.raises(InputError, match=r"line 12348, column 'by_nT': not a number: '2.5x'"):
        csvfile.read_table(path).number("by_nT")
    rows[12_345] = rows[12_345].replace("2.5x", "NaN")  # read by the C parser, refused after
    path.write_text("# c\ntime_s,sensor_id,bx_nT,by_nT,bz_nT\n" + "\n".join(rows) + "\n")
    t = csvfile.read_table(path)
    assert isinstance(t, fastcsv.FastTable)
    assert t.number("bx_nT").shape == (20_000,)
    with pytest.raises(InputError, match=r"line 12348, column 'by_nT': not a finite number: 'NaN'"):
        t.number("by_nT")


def test_pass_read_the_same_by_both_readers(tmp_path, monkeypatch):
    passes, _, _ = simulate(scenario(), "H-H(5)", seed=0)
    write_pass(passes[0], tmp_path / "p")
    monkeypatch.setattr(csvfile, "FAST_MIN_BYTES", 0)
    fast = read_pass(tmp_path / "p")
    monkeypatch.setattr(csvfile, "FAST_MIN_BYTES", 1 << 62)
    exact = read_pass(tmp_path / "p")
    assert list(fast.sensors) == list(exact.sensors)
    for sid, s in fast.sensors.items():
        assert s.time_s.tobytes() == exact.sensors[sid].time_s.tobytes()
        assert s.b_nT.tobytes() == exact.sensors[sid].b_nT.tobytes()
    for a, b in ((fast.nav, exact.nav), (fast.monitor, exact.monitor)):
        for x, y in zip(vars(a).values(), vars(b).values()):
            if isinstance(x, np.ndarray):
                assert x.tobytes() == y.tobytes()
            else:
                assert x == y  # (the file read)


def test_a_fast_table_is_freed_without_the_garbage_collector(tmp_path):
    """Its columns (tens of MB for a pass) go when the table does, not at the next collection."""
    import gc
    import weakref

    path = tmp_path / "big.csv"
    rows = np.arange(40_000)
    path.write_text("time_s,bx_nT\n" + "".join(f"{r},{r * 0.5}\n" for r in rows))
    gc.disable()
    try:
        table = csvfile.read_table(path, ("time_s", "bx_nT"))
        assert isinstance(table, fastcsv.FastTable)  # the C reader read it
        np.testing.assert_array_equal(table.number("time_s"), rows)
        assert table.columns["bx_nT"][1] == "0.5"  # cells still come from the exact reader
        gone = weakref.ref(table)
        del table
        assert gone() is None
    finally:
        gc.enable()


def test_passes_read_together_are_read_as_one_by_one_and_fail_at_the_first(tmp_path):
    from arraycal.io.passdir import read_passes

    passes, _, _ = simulate(scenario(), "H-H(5)", seed=0)
    for name in ("a", "b", "c"):
        write_pass(passes[0], tmp_path / name)
    (tmp_path / "b" / "nav.csv").write_text("time_s\n1\n")
    (tmp_path / "c" / "sensors.csv").write_text("nonsense\n")
    dirs = [tmp_path / n for n in ("a", "b", "c")]
    with pytest.raises(InputError) as err:
        read_passes(dirs)
    with pytest.raises(InputError) as one:
        [read_pass(d) for d in dirs]
    assert str(err.value) == str(one.value) and "b" in str(err.value)
    both = read_passes([tmp_path / "a", tmp_path / "a"])
    alone = read_pass(tmp_path / "a")
    for p in both:
        for sid, s in alone.sensors.items():
            assert p.sensors[sid].b_nT.tobytes() == s.b_nT.tobytes()


def test_line_numbers_made_where_asked_index_as_their_array_does():
    from arraycal.io.csvfile import Lines

    lines, want = Lines(5, 12), np.arange(5, 17)
    assert len(lines) == 12 and list(lines) == list(want)
    np.testing.assert_array_equal(np.asarray(lines), want)
    for k in (0, 7, 11, -1, -12, np.int64(3)):
        assert lines[k] == want[k] and isinstance(lines[k], int)
    for s in (slice(2, 9), slice(None, None, 3), slice(10, 2), slice(-4, None), slice(8, 1, -2)):
        np.testing.assert_array_equal(np.asarray(lines[s]), want[s])
    rows = np.array([11, 0, 3, 3, -2])
    np.testing.assert_array_equal(lines[rows], want[rows])
    mask = np.arange(12) % 5 == 1
    np.testing.assert_array_equal(lines[mask], want[mask])
    assert lines[2:9][1:3][0] == want[3]
    for bad in (12, -13, np.array([0, 12]), np.ones(11, bool), np.array([0.5])):
        with pytest.raises(IndexError):
            lines[bad]


@pytest.mark.parametrize("fast", [True, False])
def test_a_released_column_is_gone_and_the_others_stay(tmp_path, fast, monkeypatch):
    if not fast:
        monkeypatch.setattr(csvfile, "FAST_MIN_BYTES", 1 << 40)  # the row-by-row reader
    path = tmp_path / "t.csv"
    rows = "".join(f"{k * 0.5},{k},S{k % 3}\n" for k in range(20_000))
    path.write_text("a,b,c\n" + rows)
    t = csvfile.read_table(path, ("a", "b", "c"), text=("c",))
    assert isinstance(t, fastcsv.FastTable) == fast
    want = t.number("b").copy()
    t.release("a")
    with pytest.raises(ValueError, match="'a' .* was released"):
        t.number("a")
    np.testing.assert_array_equal(t.number("b"), want)
    assert t.codes("c")[0] == ["S0", "S1", "S2"] and len(t) == 20_000
