"""The contract's CSV files parsed by pyarrow's C reader, where that gives exactly what the
row-by-row reader of ``csvfile`` gives; ``fast_table`` returns None where it cannot vouch.

pyarrow rather than polars: its reader is told the type of each column and converts nothing
else (no null markers, no booleans, no dates), its float parser rounds correctly (the same
doubles as Python's ``float``), and its CSV dialect is Python's (RFC 4180 quoting), so what
it accepts it reads as the csv module does; what it refuses goes to the row-by-row reader.
"""

import contextlib
import csv
import weakref
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.csv as pacsv

from ..errors import InputError
from ..heap import Giver
from .csvfile import Lines, Table, exact_table, header_names, is_preamble, release_unused

_NUMBER_CHARS = frozenset("0123456789+-.eE")
STREAM_MIN_BYTES = 64 << 20  # files this large are read from the file (``FileText``)


class FastTable(Table):
    """A ``Table`` whose columns are pyarrow arrays (float64 where the first data row held a
    plain number, else text, dictionary-encoded); a column that fails a check is read again
    row by row."""

    def __init__(self, path, arrays, lines):
        super().__init__(path, _Columns(self, list(arrays)), lines)
        self._arrays = arrays
        self._exact = None
        self._giver = Giver(release_unused)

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

    def number_into(self, out, name):
        """``number(name)`` into ``out``, a chunk of the parsed column at a time (no column
        of its own: a 400-sensor pass's three field columns, 96 MB each, each made and faulted
        in before being copied)."""
        self._check(name)
        col = self._arrays[name]
        if pa.types.is_floating(col.type):
            at = 0
            for chunk in col.chunks:
                values = chunk.to_numpy(zero_copy_only=False)
                if not np.all(np.isfinite(values)):
                    break  # (as ``number``: the row-by-row reader's answer or error)
                out[at : at + len(values)] = values
                at += len(values)
            else:
                return
        out[:] = self.exact().number(name)

    def release(self, name):
        """Let column ``name``'s parsed array go once read (``Table.release``), back to the
        system every few tens of MB (``heap.Giver``): pyarrow's threads allocated it from heaps
        that the arrays made of it do not reuse."""
        super().release(name)
        col = self._arrays.get(name)
        nbytes = 0 if col is None else col.nbytes
        del col  # (gone before the heap is given back)
        self._arrays[name] = None
        self._giver.freed(nbytes)

    def codes(self, name):
        self._check(name)
        col = self._arrays[name]
        if not pa.types.is_dictionary(col.type):
            return self.exact().codes(name)
        enc = col.unify_dictionaries().combine_chunks()  # first appearance first, as pyarrow's
        stripped = [v.strip() for v in enc.dictionary.to_pylist()]
        if "" in stripped:
            return self.exact().codes(name)
        keys = list(dict.fromkeys(stripped))
        codes = enc.indices.to_numpy()  # (int32: 12 M codes made intp took 0.05 s, 96 MB)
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


class Text:
    """A file's bytes in memory, as ``fast_table`` reads them."""

    def __init__(self, data):
        self.data = self.head = data

    def has(self, sub, start=0):
        return self.data.find(sub, start) >= 0

    def count(self, sub, start=0):
        return self.data.count(sub, start)

    def endswith(self, sub):
        return self.data.endswith(sub)

    def reader(self, offset):
        return pa.BufferReader(pa.py_buffer(self.data)[offset:])

    def changed(self):
        return False


class FileText:
    """Bytes ``start`` to ``stop`` of a large file, as ``fast_table`` reads them, never all
    in memory: searched a CHUNK at a time, its first HEAD bytes (to a line end) at hand for
    the header, parsed from the file (a 400-sensor pass's 0.8 GB sensors.csv held whole
    beside its parsed table peaked at 1.75 GB)."""

    HEAD, CHUNK = 1 << 20, 256 << 10  # (a chunk searched while it is in the cache)

    def __init__(self, path, start, stop):
        self.path, self.start, self.stop, self.data = path, start, stop, None
        self._stat, self._seen = _stat(path), None
        self._met = None  # while ``optimistic``: what the parse's reads met (``confirmed``)
        with open(path, "rb") as f:
            f.seek(start)
            head = f.read(min(self.HEAD, stop - start))
        cut = head.rfind(b"\n") + 1 if start + len(head) < stop else len(head)
        self.head = head[:cut]

    def _chunks(self):
        """(position, the byte before, bytes) of the text a CHUNK at a time, read into one
        buffer (each chunk is gone at the next: an 800 MB file searched in 0.15 s, not the 0.8
        s of a fresh 16 MB bytes object a chunk)."""
        buf = bytearray(self.CHUNK)
        with open(self.path, "rb", buffering=0) as f:
            f.seek(self.start)
            pos, last = 0, b""
            while pos < self.stop - self.start:
                n = f.readinto(memoryview(buf)[: min(self.CHUNK, self.stop - self.start - pos)])
                if not n:
                    break
                chunk = buf if n == self.CHUNK else buf[:n]
                yield pos, last, chunk
                pos, last = pos + n, bytes(chunk[-1:])

    @contextlib.contextmanager
    def optimistic(self):
        """Within: ``has`` answers no (none of NUL, a carriage return or a quote: a logger's
        file) without the pass it takes, and the parser's reads are searched for them
        instead (``confirmed``): the file read once, not twice (the search of 800 MB took 0.23 s
        from the page cache, 2.2 s in a run where the file was not cached)."""
        self._met = {"read": 0, "found": False, "start": None}
        try:
            yield
        except BaseException:
            self._met = None
            raise

    def confirmed(self):
        """Whether the optimistic answers held: the parser read the whole text and met none of
        the three (NUL and carriage returns from the start, quotes from the data's offset)."""
        met, self._met = self._met, None
        if met is None or met["start"] is None or met["found"]:
            return False
        head = self.head[: met["start"]]
        return b"\x00" not in head and b"\r" not in head and met["read"] == self.stop - self.start

    def has(self, sub, start=0):
        """Whether ``sub`` (NUL, a carriage return or a quote) is in the text from ``start``
        (within the head): from its last place, found in one pass for the three (no, while
        ``optimistic``)."""
        if self._met is not None:
            return False
        if self._seen is None:
            self._seen = dict.fromkeys((b"\x00", b"\r", b'"'), -1)
            for pos, _, chunk in self._chunks():
                for k in self._seen:
                    at = chunk.rfind(k)
                    if at >= 0:
                        self._seen[k] = pos + at
        return self._seen[sub] >= start

    def count(self, sub, start=0):
        """How often ``sub`` (one or two bytes) is in the text from ``start`` (within the
        head): a pass of its own, a pair across two chunks counted once."""
        total = sum(
            ((last if len(sub) > 1 else b"") + chunk).count(sub)
            for _, last, chunk in self._chunks()
        )
        return total - self.head.count(sub, 0, start)

    def endswith(self, sub):
        with open(self.path, "rb") as f:
            f.seek(self.stop - len(sub))
            return f.read(len(sub)) == sub

    def changed(self):
        """Whether the file changed while it was read (a logger writing it): its bytes in
        memory, a snapshot, are then read instead."""
        return _stat(self.path) != self._stat

    def reader(self, offset):
        f = pa.OSFile(str(self.path))
        f.seek(self.start + offset)
        if self._met is not None:  # (a parse again starts the count again)
            self._met.update(read=offset, found=False, start=offset)
        return _Window(f, self.stop, self._met)


def _stat(path):
    st = Path(path).stat()
    return st.st_size, st.st_mtime_ns


class _Window:
    """A pyarrow file read up to byte ``stop``; with ``met`` (``FileText.optimistic``'s), the
    bytes read counted and searched for NUL, carriage returns and quotes."""

    def __init__(self, f, stop, met=None):
        self._f, self._stop, self._met = f, stop, met

    def read(self, n=-1):
        left = self._stop - self._f.tell()
        data = self._f.read(left if n is None or n < 0 else min(n, left))
        if self._met is not None:
            self._met["read"] += len(data)
            self._met["found"] |= any(b in data for b in (b"\x00", b"\r", b'"'))
        return data

    def close(self):
        self._f.close()

    @property
    def closed(self):
        return self._f.closed


def fast_table(path, text_or_data, text=()):
    """``Table`` of contract CSV file ``path`` (its bytes, a ``Text`` or a ``FileText``) by
    pyarrow, or None where the row-by-row reader must read it (its answer, or error, then
    stands). ``text`` names columns read as text whatever their first cell. A large file
    (``FileText``) is parsed first as if it held no NUL, carriage return or quote, and again
    as it is where the parse's reads met one (``FileText.optimistic``)."""
    src = text_or_data if isinstance(text_or_data, (Text, FileText)) else Text(text_or_data)
    if isinstance(src, FileText):
        with src.optimistic():
            table = _fast_table(path, src, text)
        if src.confirmed():
            return table
    return _fast_table(path, src, text)


def _fast_table(path, src, text):
    if src.has(b"\x00") or (src.has(b"\r") and src.count(b"\r") != src.count(b"\r\n")):
        return None  # NUL bytes and lone carriage returns: the csv module's business
    head = _first_row(src.head, 0, is_preamble)
    if head is None:
        return None
    row, header_line, offset = head
    try:
        names = header_names(row, path, header_line)
    except InputError:
        return None
    first = _first_row(src.head, offset, lambda r: not r or not "".join(r).strip())
    if first is None or len(first[0]) != len(names):
        return None
    numeric = [n not in text and _plain_number(c) for n, c in zip(names, first[0])]
    if not any(numeric) or src.head.startswith(b"\xef\xbb\xbf", offset):
        return None  # a float column proves that no row is blank; pyarrow drops a BOM
    quoted = src.has(b'"', offset)
    # first as if every line held a row (an empty line then fails as a short row)
    table = _parse(src, offset, numeric=numeric, quoted=quoted, skip_empty=False)
    if table is not None:
        lines = Lines(header_line + 1, table.num_rows)
        # with quotes a row may run over lines: then there are fewer rows than lines
        if quoted and table.num_rows != src.count(b"\n", offset) + (not src.endswith(b"\n")):
            return None
    elif quoted or src.data is None:
        return None  # (empty lines in a large file: the caller reads it whole)
    else:  # empty lines, left out by both readers
        table = _parse(src, offset, numeric=numeric, quoted=quoted, skip_empty=True)
        lines = None if table is None else _nonempty_lines(src.data, offset, table.num_rows)
        if lines is None:
            return None
        lines = header_line + lines
    if src.changed():
        return None
    arrays = {n: table.column(i) for i, n in enumerate(names)}
    return FastTable(path, arrays, lines)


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


def _parse(src, offset, *, numeric, quoted, skip_empty):
    names = [f"c{i}" for i in range(len(numeric))]
    # text as a dictionary (codes, and each distinct cell once): sensor_id's 12 M cells of a
    # 400-sensor pass took 7.8 s to read as strings, 4.9 s so
    text = pa.dictionary(pa.int32(), pa.string())
    types = {c: pa.float64() if num else text for c, num in zip(names, numeric)}
    try:
        with contextlib.closing(src.reader(offset)) as source:
            return pacsv.read_csv(
                source,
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
