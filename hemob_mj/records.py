"""MCAP message records of a block of log rows, assembled in compiled code.

:func:`hemob_mj.runner.block_messages` encodes a block's numbers in one ``orjson`` pass and
splices them into each message's template with Python's ``%``; the log then packs each
message's record header. Both are Python work per message (~35 µs a row of four or five
messages, most of the logging's cost on one CPU). Here the same orjson text is cut into its
numbers and the records are written, header and JSON, by one numba function over the whole
block: the bytes are those of ``block_messages`` packed by ``McapLog.write_many``, which stay
the reference (tests/test_log.py compares the files byte for byte).

A template is compiled once into a program of literal byte runs and slots: a slot takes a
number of the row (a column of the block's matrix) or the row's Foxglove time stamp.
"""
from __future__ import annotations

import functools
import math

import numba
import numpy as np

SLOT_STAMP = -1     # a slot that takes the row's {"sec":…,"nsec":…}
HEADER = 31         # a message record's header: opcode, length, channel, sequence, two times


def compile_template(template: bytes, columns) -> tuple[list[bytes], list[int]]:
    """A %-template (``%b`` a slot, ``%%`` a literal %) as its literal runs (one more than
    slots) and the column (or SLOT_STAMP) each slot takes, in order."""
    runs, cur, i = [], bytearray(), 0
    while i < len(template):
        c = template[i:i + 2]
        if c == b"%%":
            cur += b"%"
            i += 2
        elif c == b"%b":
            runs.append(bytes(cur))
            cur = bytearray()
            i += 2
        elif template[i:i + 1] == b"%":
            raise ValueError(f"template: unsupported directive {c!r}")
        else:
            cur += template[i:i + 1]
            i += 1
    runs.append(bytes(cur))
    columns = list(columns)
    if len(columns) != len(runs) - 1:
        raise ValueError(f"template: {len(runs) - 1} slots, {len(columns)} columns")
    return runs, columns


def _spans(runs, slots):
    """Slots of consecutive columns with only a comma between them merged into one span
    (orjson's text has those numbers side by side, comma-separated: "a,b,c,d" is copied in
    one piece): (literal runs, [(first column or SLOT_STAMP, count)])."""
    out_runs, out = [runs[0]], []
    for r, slot in enumerate(slots):
        if out and slot >= 0 and out[-1][0] >= 0 and out_runs[-1] == b"," \
                and slot == out[-1][0] + out[-1][1]:
            out_runs.pop()
            out[-1] = (out[-1][0], out[-1][1] + 1)
        else:
            out.append((slot, 1))
        out_runs.append(runs[r + 1])
    return out_runs, out


@functools.lru_cache(maxsize=32)
def program(templates: tuple) -> tuple:
    """The programs of a row's messages, ``templates`` a tuple of (channel, template,
    columns): (lits, lit_off, lit_len, ops, msg_ch, msg_op0, msg_nop) as arrays; message m's
    ops are ops[msg_op0[m]:msg_op0[m] + msg_nop[m]], each (literal run, slot, count) — the
    literal first, then the slot's value: ``count`` numbers from column ``slot`` on (as one
    span of the text), the row's stamp (SLOT_STAMP), or nothing (-2, after the last run)."""
    lits, lit_off, lit_len, ops, msg_ch, msg_op0, msg_nop = bytearray(), [], [], [], [], [], []
    for ch, tpl, cols in templates:
        runs, slots = _spans(*compile_template(tpl, cols))
        msg_ch.append(ch)
        msg_op0.append(len(ops))
        for r, run in enumerate(runs):
            lit_off.append(len(lits))
            lit_len.append(len(run))
            lits += run
            ops.append((len(lit_off) - 1, *(slots[r] if r < len(slots) else (-2, 0))))
        msg_nop.append(len(runs))
    return (np.frombuffer(bytes(lits), dtype=np.uint8).copy(), np.array(lit_off, np.int64),
            np.array(lit_len, np.int64), np.array(ops, np.int64).reshape(-1, 3),
            np.array(msg_ch, np.int64), np.array(msg_op0, np.int64), np.array(msg_nop, np.int64))


@numba.njit(cache=True)
def _tokens(text, n, width, start, end):
    """The start and end of each number of orjson's text of an (n, width) float array
    ("[[a,b,…],[…]]": numbers or null, no spaces), row-major. Returns (the count found,
    the longest)."""
    k = 0
    longest = 0
    i = 0
    m = text.shape[0]
    cap = n * width
    while i < m:
        c = text[i]
        if c == 91 or c == 93 or c == 44:          # [ ] ,
            i += 1
            continue
        j = i + 1
        while j < m and text[j] != 44 and text[j] != 93:
            j += 1
        if k < cap:
            start[k] = i
            end[k] = j
        longest = max(longest, j - i)
        k += 1
        i = j
    return k, longest


@numba.njit(cache=True, inline="always")
def _put_u(out, o, v, nbytes):
    for b in range(nbytes):
        out[o + b] = (v >> (8 * b)) & 0xFF


@numba.njit(cache=True)
def _put_int(out, o, v):
    """The decimal digits of int ``v`` at ``o`` (as Python's %d); returns the new offset."""
    if v < 0:
        out[o] = 45
        o += 1
        v = -v
    digits = 1
    p = 10
    while v >= p and digits < 19:
        digits += 1
        p *= 10
    for d in range(digits - 1, -1, -1):
        out[o + d] = 48 + v % 10
        v //= 10
    return o + digits


_STAMP0 = tuple(b'{"sec":')
_STAMP1 = tuple(b',"nsec":')


@numba.njit(cache=True, inline="always")
def _bound(ops, q0, q1, lit_len, longest):
    """Bytes that ops q0..q1-1 write at most: their literals, each slot's numbers at the
    longest (and the commas between), the stamps."""
    size = 0
    for q in range(q0, q1):
        size += lit_len[ops[q, 0]]
        if ops[q, 1] >= 0:
            size += (longest + 1) * ops[q, 2]
        elif ops[q, 1] == SLOT_STAMP:
            size += len(_STAMP0) + len(_STAMP1) + 1 + 40
    return size


@numba.njit(cache=True, inline="always")
def _emit(out, p, ops, q0, q1, lits, lit_off, lit_len, text, start, end, k0, sec, nsec):
    """Ops q0..q1-1 at ``out[p:]`` for the row whose first number is token ``k0``: each op's
    literal run, then its span of numbers or the stamp. Returns the new offset."""
    for q in range(q0, q1):
        li, slot = ops[q, 0], ops[q, 1]
        a, size = lit_off[li], lit_len[li]
        out[p:p + size] = lits[a:a + size]
        p += size
        if slot >= 0:
            k = k0 + slot
            a = start[k]
            size = end[k + ops[q, 2] - 1] - a
            out[p:p + size] = text[a:a + size]
            p += size
        elif slot == SLOT_STAMP:
            for c in _STAMP0:
                out[p] = c
                p += 1
            p = _put_int(out, p, sec)
            for c in _STAMP1:
                out[p] = c
                p += 1
            p = _put_int(out, p, nsec)
            out[p] = 125                               # }
            p += 1
    return p


@numba.njit(cache=True, nogil=True)
def assemble(text, n, width, ns, lits, lit_off, lit_len, ops, msg_ch, msg_op0, msg_nop, out, rec_start):
    """The MCAP message records of ``n`` rows into ``out``: for each row, each message of
    the program in order, a record (opcode 0x05, length, channel, sequence 0, log and
    publish time ``ns[row]``) whose JSON is the message's literal runs with the row's numbers
    (tokens of ``text``) and time stamp in its slots. ``rec_start[row·messages + m]``: the
    record's offset in ``out``. Returns the bytes written; -1 if ``text`` does not hold
    n × width numbers; minus a size that suffices if ``out`` is too small (nothing written)."""
    start = np.empty(n * width, np.int64)
    end = np.empty(n * width, np.int64)
    found, longest = _tokens(text, n, width, start, end)
    if found != n * width:
        return -1
    nmsg = msg_ch.shape[0]
    per_row = HEADER * nmsg + _bound(ops, 0, ops.shape[0], lit_len, longest)
    if n * per_row > out.shape[0]:
        return -n * per_row
    o = 0
    for r in range(n):
        t_ns = ns[r]
        for m in range(nmsg):
            rec_start[r * nmsg + m] = o
            out[o] = 0x05
            _put_u(out, o + 9, msg_ch[m], 2)
            _put_u(out, o + 11, 0, 4)
            _put_u(out, o + 15, t_ns, 8)
            _put_u(out, o + 23, t_ns, 8)
            p = _emit(out, o + HEADER, ops, msg_op0[m], msg_op0[m] + msg_nop[m], lits, lit_off, lit_len,
                      text, start, end, r * width, t_ns // 1_000_000_000, t_ns % 1_000_000_000)
            _put_u(out, o + 1, p - o - 9, 8)            # the record's length after opcode and length
            o = p
    return o


@numba.njit(cache=True, nogil=True)
def _splice(text, n, width, lits, lit_off, lit_len, ops, out):
    """``n`` items of one template program, comma-separated: item r's slots take row r's
    numbers of ``text`` (orjson's text of an (n, width) array). Returns the bytes written,
    -1 if ``text`` does not hold n × width numbers, or minus a size that suffices."""
    start = np.empty(n * width, np.int64)
    end = np.empty(n * width, np.int64)
    found, longest = _tokens(text, n, width, start, end)
    if found != n * width:
        return -1
    per_item = 1 + _bound(ops, 0, ops.shape[0], lit_len, longest)
    if n * per_item > out.shape[0]:
        return -n * per_item
    p = 0
    for r in range(n):
        if r > 0:
            out[p] = 44                                  # ,
            p += 1
        p = _emit(out, p, ops, 0, ops.shape[0], lits, lit_off, lit_len, text, start, end, r * width, 0, 0)
    return p


def _fill(call, cap: int, what: str) -> tuple[np.ndarray, int]:
    """``call(out)`` into a buffer of ``cap`` bytes, once more at the size it asks for where
    that is too small: (the buffer, the bytes written)."""
    for _ in range(2):
        out = np.empty(cap, np.uint8)
        size = call(out)
        if size >= 0:
            return out, size
        if size == -1:
            break
        cap = -size
    raise ValueError(f"{what}: the text does not hold the array's numbers")


def records(text: bytes, n: int, width: int, ns: np.ndarray, prog: tuple) -> tuple[bytes, np.ndarray]:
    """(the records' bytes, each record's start offset in them and the end) of :func:`assemble`."""
    lits, lit_off, lit_len, ops, msg_ch, msg_op0, msg_nop = prog
    buf = np.frombuffer(text, np.uint8)
    ns = np.asarray(ns, np.int64)
    rec = np.empty(n * len(msg_ch) + 1, np.int64)
    out, size = _fill(lambda out: assemble(buf, n, width, ns, lits, lit_off, lit_len, ops, msg_ch, msg_op0,
                                           msg_nop, out, rec),
                      4 * len(text) + n * (int(lit_len.sum()) + HEADER * len(msg_ch) + 400), "records")
    rec[-1] = size
    return out[:size].tobytes(), rec


def splice(template: bytes, text: bytes, n: int, width: int) -> bytes:
    """The comma-separated items of ``template % row`` for each row of orjson's ``text`` of an
    (n, width) array, the slots taking the row's numbers in order (Python's ``%``, byte for
    byte, without its per-row cost)."""
    lits, lit_off, lit_len, ops, _, _, _ = program(((0, template, tuple(range(width))),))
    buf = np.frombuffer(text, np.uint8)
    out, size = _fill(lambda out: _splice(buf, n, width, lits, lit_off, lit_len, ops, out),
                      2 * len(text) + n * (int(lit_len.sum()) + 2) + 16, "splice")
    return out[:size].tobytes()


# ------------------------------------------------------------------ fixed-decimal numbers
FIXED_MAX = 1e11    # |x| below which the fixed-decimal text of a rounded x is orjson's
_FIXED_LONGEST = 18  # bytes of such a number at most: sign, 11 digits, point, 4 decimals (or null)


@numba.njit(cache=True, inline="always")
def _put_fixed(out, p, x, scale, decimals):
    """orjson's text of ``x``, a number numpy rounded to ``decimals`` (≤ 4) places
    (``np.round(v, decimals)``; ``scale`` = 10**decimals): its integer part, the point and the
    decimals without trailing zeros (one 0 at least), as the shortest round-trip digits of
    such a number are (below FIXED_MAX); NaN and ±inf as null. Returns the new offset, or
    -1 where ``x`` is not such a number (then nothing is written)."""
    if not math.isfinite(x):
        for c in (110, 117, 108, 108):                # null
            out[p] = c
            p += 1
        return p
    if abs(x) >= FIXED_MAX:
        return -1
    neg = x < 0.0 or (x == 0.0 and math.copysign(1.0, x) < 0.0)
    a = -x if neg else x
    k = int(np.rint(a * scale))
    if k / scale != a:                                # not rounded to ``decimals`` places
        return -1
    if neg:
        out[p] = 45                                   # -
        p += 1
    ip = k // scale
    fp = k - ip * scale
    p = _put_int(out, p, ip)
    out[p] = 46                                       # .
    p += 1
    if fp == 0:
        out[p] = 48
        return p + 1
    d = decimals
    while fp % 10 == 0:
        fp //= 10
        d -= 1
    for b in range(d - 1, -1, -1):
        out[p + b] = 48 + fp % 10
        fp //= 10
    return p + d


@numba.njit(cache=True, nogil=True)
def _splice_fixed(values, scale, decimals, lits, lit_off, lit_len, ops, out):
    """:func:`_splice` of the rows of ``values`` (n, width), each column rounded to
    ``decimals[c]`` places (``scale[c]`` = 10**decimals[c]), its numbers written by
    :func:`_put_fixed` instead of cut from orjson's text. Returns the bytes written, -1
    where a value is not so rounded, or minus a size that suffices."""
    n = values.shape[0]
    per_item = 1 + _bound(ops, 0, ops.shape[0], lit_len, _FIXED_LONGEST)
    if n * per_item > out.shape[0]:
        return -n * per_item
    p = 0
    for r in range(n):
        if r > 0:
            out[p] = 44                                  # ,
            p += 1
        for q in range(ops.shape[0]):
            li, slot = ops[q, 0], ops[q, 1]
            a, size = lit_off[li], lit_len[li]
            out[p:p + size] = lits[a:a + size]
            p += size
            if slot >= 0:
                for c in range(slot, slot + ops[q, 2]):
                    if c > slot:
                        out[p] = 44
                        p += 1
                    p = _put_fixed(out, p, values[r, c], scale[c], decimals[c])
                    if p < 0:
                        return -1
            elif slot == SLOT_STAMP:
                return -1                                # no stamps here
    return p


def splice_fixed(template: bytes, values: np.ndarray, decimals) -> bytes | None:
    """:func:`splice` of orjson's text of ``values`` (n, width), whose column c numpy rounded
    to ``decimals[c]`` (0 to 4) places, without orjson: the same bytes, the numbers written
    from their decimal digits. None where a value is not so rounded or too large
    (FIXED_MAX): the caller then takes :func:`splice`."""
    values = np.ascontiguousarray(values, float)
    n, width = values.shape
    dec = np.asarray(decimals, np.int64)
    if dec.shape != (width,) or dec.min(initial=0) < 0 or dec.max(initial=0) > 4:
        raise ValueError("splice_fixed: one number of decimals (0 to 4) a column")
    lits, lit_off, lit_len, ops, _, _, _ = program(((0, template, tuple(range(width))),))
    scale = 10 ** dec
    out = np.empty(n * (1 + int(lit_len.sum()) + (_FIXED_LONGEST + 1) * width) + 16, np.uint8)
    size = _splice_fixed(values, scale, dec, lits, lit_off, lit_len, ops, out)
    if size < 0:
        return None
    return out[:size].tobytes()
