"""CSV tables of the file contract: comment lines, columns found by name, line-numbered errors.

A file is read by a C parser (``fastcsv``, pyarrow) when it can vouch for giving exactly what
the row-by-row reader here gives (the same rows, cells and line numbers); otherwise, and
whenever a value fails a check there, the row-by-row reader reads the file again and its
answer (or its precise error: file, line, column) stands.
"""

import csv
import io
import math
import sys
import warnings
from pathlib import Path

import numpy as np

from ..errors import InputError
from ..heap import give_back
from .atomic import write_text

# below this size the row-by-row reader is as fast as starting the C parser (bytes)
FAST_MIN_BYTES = 1 << 18
BOM = b"\xef\xbb\xbf"  # UTF-8's byte order mark, which spreadsheets write


class Lines:
    """The line numbers of rows that lie on consecutive lines, row k on line ``first + k``,
    made where asked for: an array of them was 95 MB for a 400-sensor pass's 12 M rows, and
    twice that while it was made, to name a line in an error. Indexed as an array is (a row,
    a slice, rows by index or mask); ``np.asarray`` makes the array."""

    def __init__(self, first, n):
        self.first, self.n = int(first), int(n)

    def __len__(self):
        return self.n

    def __iter__(self):
        return iter(range(self.first, self.first + self.n))

    def __array__(self, dtype=None, copy=None):
        return np.arange(self.first, self.first + self.n, dtype=dtype)

    def __getitem__(self, k):
        if isinstance(k, slice):
            start, stop, step = k.indices(self.n)
            if step == 1:
                return Lines(self.first + start, max(stop - start, 0))
            return self.first + np.arange(start, stop, step)
        k = np.asarray(k)
        if k.dtype == bool:
            if k.shape != (self.n,):
                raise IndexError(f"a mask of {k.shape} for {self.n} rows")
            return self.first + np.flatnonzero(k)
        if k.dtype.kind not in "iu":
            raise IndexError(f"rows indexed by {k.dtype}")
        k = np.where(k < 0, k + self.n, k)
        if k.size and (k.min() < 0 or k.max() >= self.n):
            raise IndexError(f"row index outside {self.n} rows")
        return self.first + int(k) if k.ndim == 0 else self.first + k


class Table:
    """A CSV file read into columns. ``lines[k]`` is the file line number of data row k;
    ``columns`` maps each name (in file order) to its stripped cells (a list of str)."""

    def __init__(self, path, columns, lines):
        self.path = Path(path)
        self.columns = columns
        self.lines = lines
        self.size = None  # bytes of the file read (None: all), see ``read_table``'s ``logged``
        self.released = set()  # columns let go once read (``release``)

    def __len__(self):
        return len(self.lines)

    def has(self, name):
        return name in self.columns

    def text(self, name):
        """Column ``name`` as an array of stripped strings; a missing or empty cell is an error."""
        keys, codes = self.codes(name)
        return np.array(keys, dtype=object)[codes]

    def codes(self, name):
        """Column ``name`` as its distinct stripped strings ``keys`` (a list, in no promised
        order) and ``codes`` (int array): cell k is ``keys[codes[k]]``. An empty cell is an
        error."""
        col = self._get(name)
        index = {}
        codes = np.fromiter((index.setdefault(v, len(index)) for v in col), np.intp, len(col))
        if "" in index:
            k = int(np.flatnonzero(codes == index[""])[0])
            raise InputError("empty value", self.path, int(self.lines[k]), name)
        return list(index), codes

    def number_into(self, out, name):
        """``number(name)`` written into ``out`` (n,), which may be a column of a larger array."""
        out[:] = self.number(name)

    def number(self, name, finite=True):
        """Column ``name`` as floats; non-numeric (or with ``finite`` NaN/inf) cells are errors."""
        col = self._get(name)
        try:
            values = np.array(col, dtype=float)
        except ValueError:
            values = None
        if values is None or (finite and not np.all(np.isfinite(values))):
            for k, v in enumerate(col):
                try:
                    x = float(v)
                except ValueError:
                    raise InputError(
                        f"not a number: {v!r}", self.path, int(self.lines[k]), name
                    ) from None
                if finite and not math.isfinite(x):
                    raise InputError(
                        f"not a finite number: {v!r}", self.path, int(self.lines[k]), name
                    )
        return values

    def numbers(self, names):
        """Several numeric columns stacked as an array of shape (N, len(names))."""
        return np.stack([self.number(n) for n in names], axis=-1)

    def require(self, names):
        """Raise InputError naming the first of ``names`` that is not a column."""
        for name in names:
            self._check(name)

    def release(self, name):
        """Let column ``name``'s cells go once read (a 400-sensor pass's columns are 95 MB
        each); asking for it again is a programming error."""
        self.released.add(name)
        if name in self.columns:
            self.columns[name] = None

    def _check(self, name):
        if name in self.released:
            raise ValueError(f"column '{name}' of {self.path} was released")
        if name not in self.columns:
            raise InputError(
                f"missing column '{name}' (columns found: {', '.join(self.columns)})"
                + separator_hint(list(self.columns)),
                self.path,
            )

    def _get(self, name):
        self._check(name)
        return self.columns[name]


def read_table(path, required=(), text=(), *, logged=False):
    """Read a contract CSV file: ``#`` comment lines before the header, one header row, data rows.
    A UTF-8 byte order mark (spreadsheets write one) is skipped. With ``logged`` (a logger's
    record: nav.csv, sensors.csv, monitor.csv) a last line without its line end, cut off by a
    copy made while the logger was still writing, is left out with a warning naming it.

    Raises InputError naming the file (and line) if it is missing, empty, ragged, has a quote
    that is never closed, or lacks one of the ``required`` columns. ``text`` names columns that
    hold text (read as such by the C parser; a hint for speed, the result is the same without
    it).
    """
    path = Path(path)
    size = complete_size(path) if logged else None
    table = None
    n = _size(path)
    if n >= FAST_MIN_BYTES:
        from .fastcsv import STREAM_MIN_BYTES, FileText, fast_table

        if n >= STREAM_MIN_BYTES:  # counted and parsed from the file, never all in memory
            with open(path, "rb") as f:
                start = len(BOM) if f.read(len(BOM)) == BOM else 0
            table = fast_table(path, FileText(path, start, n if size is None else size), text)
        if table is None:  # small, or what the streamed reader cannot vouch for
            data = read_bytes(path)[:size]
            table = fast_table(path, data[len(BOM) :] if data.startswith(BOM) else data, text)
    if table is None:
        table = exact_table(path, size)
    table.size = size
    table.require(required)
    return table


def complete_size(path):
    """The bytes of file ``path`` up to its last line end where its last line has none (and
    is not blank), with a warning naming that line; else None (all of it)."""
    try:
        with open(path, "rb") as f:
            n = f.seek(0, 2)
            f.seek(max(0, n - 4096))
            tail = f.read()
    except OSError:
        return None  # the reader says what is wrong
    cut = max(tail.rfind(b"\n"), tail.rfind(b"\r")) + 1
    if cut == 0 or not tail[cut:].strip():
        return None  # one line, or a line end at the end
    keep = n - len(tail) + cut
    line = read_bytes(path).count(b"\n", 0, keep) + 1
    warnings.warn(
        f"{path}, line {line}: the last line has no line end (the file was copied while "
        "being written?): left out",
        stacklevel=4,
    )
    return keep


def release_unused():
    """Give the memory freed after reading a large file back to the system: the C parser's
    pools and the C library's (glibc keeps freed blocks for reuse: ``malloc_trim``); after the
    large files nothing reuses it."""
    if "pyarrow" in sys.modules:
        pa = sys.modules["pyarrow"]
        for pool in (pa.default_memory_pool(), pa.system_memory_pool()):
            pool.release_unused()
    give_back()


def _size(path):
    try:
        return path.stat().st_size
    except OSError:
        return 0  # the row-by-row reader says what is wrong


def read_bytes(path):
    try:
        return Path(path).read_bytes()
    except FileNotFoundError:
        raise InputError("file not found", path) from None
    except OSError as err:
        raise InputError(f"cannot read: {err.strerror}", path) from None


def separator_hint(names):
    """What to say of a header read as one column that holds another separator (a spreadsheet's
    ';', a tab): '' otherwise."""
    seps = [s for s in (";", "\t", "|") if len(names) == 1 and s in names[0]]
    if not seps:
        return ""
    shown = "a tab" if seps[0] == "\t" else f"'{seps[0]}'"
    return f"; the header's names are separated by {shown}: the contract's CSV files use commas"


def exact_table(path, size=None):
    """The row-by-row reader (Python's csv module): the reference for every file (its first
    ``size`` bytes where given)."""
    path = Path(path)
    try:
        text = read_bytes(path)[:size].decode("utf-8-sig")
    except UnicodeDecodeError as err:
        raise InputError(f"not UTF-8 text ({err.reason} at byte {err.start})", path) from None
    rows = csv.reader(io.StringIO(text))
    header, header_line = None, 0
    names, cells, lines = [], [], []
    for start, row in _rows(rows, path):
        lineno = rows.line_num
        if header is None:
            if is_preamble(row):
                continue
            header, header_line = header_names(row, path, lineno), lineno
            names = header
            continue
        if not row or not "".join(row).strip():
            continue
        if len(row) != len(names):
            if any("\n" in c or "\r" in c for c in row):
                raise InputError('a quote (") opened on this line is never closed', path, start)
            raise InputError(
                f"{len(row)} fields, header has {len(names)}" + separator_hint(names),
                path,
                lineno,
            )
        cells.append([c.strip() for c in row])
        lines.append(lineno)
    if header is None:
        raise InputError("empty file: no header row", path)
    if not cells:
        raise InputError(f"no data rows after the header on line {header_line}", path)
    columns = {n: [r[i] for r in cells] for i, n in enumerate(names)}
    return Table(path, columns, np.array(lines))


def _rows(rows, path):
    """(first line, row) of each of the csv reader's rows; a field past the csv module's size
    limit (a junk line, or a quote left open) is an InputError naming the line it starts on."""
    start = 1
    while True:
        try:
            row = next(rows)
        except StopIteration:
            return
        except csv.Error as err:
            raise InputError(
                f'not CSV from this line on ({err}): a junk line, or a quote (") that is '
                "never closed?",
                path,
                start,
            ) from None
        yield start, row
        start = rows.line_num + 1


def is_preamble(row):
    """A row before the header that is not the header: blank, or a ``#`` comment."""
    return not row or not "".join(row).strip() or row[0].lstrip().startswith("#")


def header_names(row, path, lineno):
    """The stripped column names of header ``row``; duplicates are an error."""
    header = [h.strip() for h in row]
    dup = {h for h in header if header.count(h) > 1}
    if dup:
        raise InputError(f"duplicate column name(s) {sorted(dup)}", path, lineno)
    return header


def format_csv(columns, comments=()):
    """CSV text from an ordered mapping name -> sequence; floats printed to round-trip exactly."""
    names = list(columns)
    n = len(next(iter(columns.values()))) if columns else 0
    out = io.StringIO()
    for c in comments:
        out.write(f"# {c}\n")
    w = csv.writer(out, lineterminator="\n")
    w.writerow(names)
    cols = [_format_column(columns[k]) for k in names]
    if any(len(c) != n for c in cols):
        raise ValueError("format_csv: columns of different lengths")
    w.writerows(zip(*cols))
    return out.getvalue()


def write_csv(path, columns, comments=()):
    """Write a CSV file atomically (see ``format_csv``)."""
    write_text(path, format_csv(columns, comments))


def _format_column(values):
    arr = np.asarray(values)
    if arr.dtype.kind == "f":
        return list(map(repr, arr.astype(float).tolist()))  # Python floats: repr round-trips
    return [str(v) for v in arr]
