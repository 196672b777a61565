"""The contract's CSV files parsed by pyarrow's C reader, where that gives exactly what the
row-by-row reader of ``csvfile`` gives; ``fast_table`` returns None where it cannot vouch.

pyarrow rather than polars: its reader is told the type of each column and converts nothing
else (no null markers, no booleans, no dates), its float parser rounds correctly (the same
doubles as Python's ``float``), and its CSV dialect is Python's (RFC 4180 quoting), so what
it accepts it reads as the csv module does; what it refuses goes to the row-by-row reader.
"""

import csv
import weakref

import numpy as np
import pyarrow as pa
import pyarrow.compute as pc
import pyarrow.csv as pacsv

from ..errors import InputError
from .csvfile import Table, exact_table, header_names, is_preamble

_NUMBER_CHARS = frozenset("0123456789+-.eE")


class FastTable(Table):
    """A ``Table`` whose columns are pyarrow arrays (float64 where the first data row held a
    plain number, else text); a column that fails a check is read again row by row."""

    def __init__(self, path, arrays, lines):
        super().__init__(path, _Columns(self, list(arrays)), lines)
        self._arrays = arrays
        self._exact = None

    def exact(self):
        """The same file read by the row-by-row reader (once)."""
        if self._exact is None:
            self._exact = exact_table(self.path, self.size)
        return self._exact

    def number(self, name, finite=True):
        self._check(name)
        col = self._arrays[name]
        if pa.types.is_floating(col.type):
            values = col.to_numpy()
            # NaN and inf, and the rare text the C parser reads as NaN ("nan(1)") where
            # Python's float refuses it, are left to the row-by-row reader
            if np.all(np.isfinite(values)):
                return values if values.flags.writeable else values.copy()
        return self.exact().number(name, finite)

    def codes(self, name):
        self._check(name)
        col = self._arrays[name]
        if not pa.types.is_string(col.type):
            return self.exact().codes(name)
        enc = pc.dictionary_encode(col.combine_chunks())
        stripped = [v.strip() for v in enc.dictionary.to_pylist()]
        if "" in stripped:
            return self.exact().codes(name)
        keys = list(dict.fromkeys(stripped))
        codes = enc.indices.to_numpy().astype(np.intp)
        if len(keys) < len(stripped):  # cells equal once stripped
            where = {k: i for i, k in enumerate(keys)}
            codes = np.array([where[s] for s in stripped], np.intp)[codes]
        return keys, codes


class _Columns(dict):
    """Column names in file order; the cells of one, when asked for, from the exact reader."""

    def __init__(self, table, names):
        super().__init__(dict.fromkeys(names))
        # weakly: a cycle would keep a file's columns (tens of MB) until the garbage collector
        self._table = weakref.ref(table)

    def __getitem__(self, name):
        dict.__getitem__(self, name)
        return self._table().exact().columns[name]

    def get(self, name, default=None):
        return self[name] if name in self else default

    def values(self):
        return [self[n] for n in self]

    def items(self):
        return [(n, self[n]) for n in self]


def fast_table(path, data, text=()):
    """``Table`` of contract CSV file ``path`` (its bytes ``data``) by pyarrow, or None where
    the row-by-row reader must read it (its answer, or error, then stands). ``text`` names
    columns read as text whatever their first cell."""
    if b"\x00" in data or (b"\r" in data and data.count(b"\r") != data.count(b"\r\n")):
        return None  # NUL bytes and lone carriage returns: the csv module's business
    head = _first_row(data, 0, is_preamble)
    if head is None:
        return None
    row, header_line, offset = head
    try:
        names = header_names(row, path, header_line)
    except InputError:
        return None
    first = _first_row(data, offset, lambda r: not r or not "".join(r).strip())
    if first is None or len(first[0]) != len(names):
        return None
    numeric = [n not in text and _plain_number(c) for n, c in zip(names, first[0])]
    if not any(numeric) or data.startswith(b"\xef\xbb\xbf", offset):
        return None  # a float column proves that no row is blank; pyarrow drops a BOM
    quoted = data.find(b'"', offset) >= 0
    buf = pa.py_buffer(data)[offset:]
    # first as if every line held a row (an empty line then fails as a short row)
    table = _parse(buf, numeric, quoted, skip_empty=False)
    if table is not None:
        lines = np.arange(1, table.num_rows + 1)
        # with quotes a row may run over lines: then there are fewer rows than lines
        if quoted and table.num_rows != data.count(b"\n", offset) + (not data.endswith(b"\n")):
            return None
    elif quoted:
        return None
    else:  # empty lines, left out by both readers
        table = _parse(buf, numeric, quoted, skip_empty=True)
        lines = None if table is None else _nonempty_lines(data, offset, table.num_rows)
        if lines is None:
            return None
    arrays = {n: table.column(i) for i, n in enumerate(names)}
    return FastTable(path, arrays, header_line + lines)


def _first_row(data, start, skip):
    """The first csv row from byte ``start`` that ``skip`` does not skip: (row, its last
    line's number counted from ``start``'s line as 1, byte offset after it), or None."""
    end = [start]

    def lines():
        pos = start
        while pos < len(data):
            nl = data.find(b"\n", pos)
            nl = len(data) if nl < 0 else nl + 1
            line = data[pos:nl]
            pos = end[0] = nl
            yield line.decode("utf-8").replace("\r\n", "\n")

    rows = csv.reader(lines())
    try:
        for row in rows:
            if not skip(row):
                return row, rows.line_num, end[0]
    except (UnicodeDecodeError, csv.Error):
        return None
    return None


def _plain_number(cell):
    s = cell.strip()
    if not s or not set(s) <= _NUMBER_CHARS:
        return False
    try:
        float(s)
    except ValueError:
        return False
    return True


def _parse(buf, numeric, quoted, skip_empty):
    names = [f"c{i}" for i in range(len(numeric))]
    types = {c: pa.float64() if num else pa.string() for c, num in zip(names, numeric)}
    try:
        return pacsv.read_csv(
            pa.BufferReader(buf),
            read_options=pacsv.ReadOptions(column_names=names),
            parse_options=pacsv.ParseOptions(
                newlines_in_values=quoted, ignore_empty_lines=skip_empty
            ),
            convert_options=pacsv.ConvertOptions(
                column_types=types,
                null_values=[],
                true_values=[],
                false_values=[],
                strings_can_be_null=False,
                quoted_strings_can_be_null=False,
                check_utf8=True,
            ),
        )
    except (pa.ArrowInvalid, pa.ArrowNotImplementedError):
        return None


def _nonempty_lines(data, offset, rows):
    """Line numbers (1 for the line at byte ``offset``) of the lines that are not empty, if
    there are ``rows`` of them; else None."""
    buf = np.frombuffer(data, np.uint8)[offset:]
    ends = np.flatnonzero(buf == 10)
    n_lines = len(ends) + (not data.endswith(b"\n"))
    starts = np.concatenate(([0], ends + 1))[:n_lines]
    stops = np.concatenate((ends, [len(buf)]))[:n_lines]
    length = stops - starts
    cr = buf[np.minimum(starts, len(buf) - 1)] == 13
    keep = np.flatnonzero((length > 1) | ((length == 1) & ~cr))
    return keep + 1 if len(keep) == rows else None
