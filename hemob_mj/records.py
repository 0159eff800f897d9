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

The work is done a machine word at a time: the text's separators are found eight bytes a
word (:func:`_separators`; :func:`_separators_bytes` is its bytewise reference) and byte
runs are copied eight bytes a load and store (:func:`_copy`), so every buffer a copy touches
has PAD bytes to spare.
"""
from __future__ import annotations

import functools
import math
import sys

import numba
import numpy as np
from llvmlite import ir
from numba import types
from numba.extending import intrinsic

SLOT_STAMP = -1     # a slot that takes the row's {"sec":…,"nsec":…}
HEADER = 31         # a message record's header: opcode, length, channel, sequence, two times
# Byte runs are copied eight bytes a word (:func:`_copy`): every array a copy reads from or
# writes to has PAD bytes past what it holds or keeps, which the last word may touch.
PAD = 8
# The separators of orjson's text are found eight bytes a word (:func:`_separators`), whose
# byte order is the machine's; elsewhere byte by byte (:func:`_separators_bytes`).
LITTLE_ENDIAN = sys.byteorder == "little"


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
    span of the text), the row's stamp (SLOT_STAMP), or nothing (-2, after the last run).
    ``lits`` ends in PAD zero bytes (for :func:`_copy`)."""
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
    return (np.frombuffer(bytes(lits) + bytes(PAD), dtype=np.uint8).copy(), np.array(lit_off, np.int64),
            np.array(lit_len, np.int64), np.array(ops, np.int64).reshape(-1, 3),
            np.array(msg_ch, np.int64), np.array(msg_op0, np.int64), np.array(msg_nop, np.int64))


@intrinsic
def _load_u64(typingctx, arr, off):
    """The eight bytes of uint8 array ``arr`` at byte ``off`` as one machine word (unaligned,
    unchecked: the caller keeps ``off + 8`` within the array's memory)."""
    sig = types.uint64(arr, off)

    def codegen(context, builder, signature, args):
        a = context.make_array(signature.args[0])(context, builder, args[0])
        ptr = builder.bitcast(builder.gep(a.data, [args[1]]), ir.IntType(64).as_pointer())
        return builder.load(ptr, align=1)
    return sig, codegen


@intrinsic
def _store_u64(typingctx, arr, off, v):
    """One machine word into uint8 array ``arr`` at byte ``off`` (unaligned, unchecked)."""
    sig = types.void(arr, off, v)

    def codegen(context, builder, signature, args):
        a = context.make_array(signature.args[0])(context, builder, args[0])
        ptr = builder.bitcast(builder.gep(a.data, [args[1]]), ir.IntType(64).as_pointer())
        builder.store(args[2], ptr, align=1)
        return context.get_dummy_value()
    return sig, codegen


@intrinsic
def _trailing_zeros(typingctx, x):
    """The count of trailing zero bits of a nonzero uint64 (LLVM's cttz)."""
    sig = types.uint64(types.uint64)

    def codegen(context, builder, signature, args):
        return builder.cttz(args[0], ir.Constant(ir.IntType(1), 1))    # 1: undefined for 0
    return sig, codegen


@numba.njit(cache=True, inline="always")
def _copy(out, p, src, a, size):
    """``out[p:p + size] = src[a:a + size]`` a word at a time: it reads up to 7 bytes past
    the run in ``src`` and writes up to 7 past it in ``out`` (both have PAD bytes to spare;
    what it writes past the run is overwritten next or lies past the bytes kept). Byte runs
    here are a few to a few hundred bytes long, where a numpy slice copy's set-up costs
    more than the copy (a block's records, one CPU: 0.53 → 0.28 µs a physics step, and 0.17
    with :func:`_separators`)."""
    q = 0
    while q < size:
        _store_u64(out, p + q, _load_u64(src, a + q))
        q += 8


_LOW7 = np.uint64(0x7F7F7F7F7F7F7F7F)
_COMMAS = np.uint64(0x2C2C2C2C2C2C2C2C)     # ","
_CLOSES = np.uint64(0x5D5D5D5D5D5D5D5D)     # "]"


@numba.njit(cache=True, inline="always")
def _zero_bytes(x):
    """0x80 in each byte of ``x`` that is zero, 0 in the others (exact: no byte's sum
    carries into the next, unlike the test that only says whether there is one)."""
    y = (x & _LOW7) + _LOW7
    return ~(y | x | _LOW7)


@numba.njit(cache=True)
def _separators(text, m, pos):
    """The offsets of every "," and "]" of ``text[:m]`` in order into ``pos`` (as many as fit);
    returns how many there are. Eight bytes a word: a word's separators are the bits of its
    zero-byte mask against each, taken lowest first (the lowest byte is the first on a
    little-endian machine, LITTLE_ENDIAN). Byte for byte what :func:`_separators_bytes`
    finds, in about half its time (a branch a byte costs more than the word's bit tricks)."""
    cap = pos.shape[0]
    nw = m // 8
    k = 0
    for w in range(nw):
        x = _load_u64(text, 8 * w)
        f = _zero_bytes(x ^ _COMMAS) | _zero_bytes(x ^ _CLOSES)
        while f != 0:
            if k < cap:
                pos[k] = 8 * w + np.int64(_trailing_zeros(f) >> np.uint64(3))
            k += 1
            f &= f - np.uint64(1)
    return _separators_bytes(text, m, pos, 8 * nw, k)      # the last bytes, fewer than a word


@numba.njit(cache=True)
def _separators_bytes(text, m, pos, start=0, k=0):
    """:func:`_separators` a byte at a time (its reference, and the path of big-endian
    machines), from byte ``start`` on, ``k`` separators found before it."""
    cap = pos.shape[0]
    for i in range(start, m):
        c = text[i]
        if c == 44 or c == 93:
            if k < cap:
                pos[k] = i
            k += 1
    return k


@numba.njit(cache=True)
def _tokens(text, m, n, width, start, end):
    """The start and end of each number of orjson's text ``text[:m]`` of an (n, width) float
    array ("[[a,b,…],[…]]": numbers or null, no spaces), row-major, from its separators: row
    r's numbers end at its first ``width`` of ``width + 1`` (commas, then "]"), after which a
    "," and "[" start the next row, or "]" ends the text. Returns (n·width, the longest), or
    (-1, 0) where the text is not so laid out."""
    if n * width == 0:
        return 0, 0
    per = width + 1
    pos = np.empty(n * per, np.int64)
    k = _separators(text, m, pos) if LITTLE_ENDIAN else _separators_bytes(text, m, pos)
    if k != n * per or m < 4 or text[0] != 91 or pos[n * per - 1] != m - 1:
        return -1, 0
    longest = 0
    for r in range(n):
        b = r * per
        a = 2 if r == 0 else pos[b - 1] + 2
        if text[a - 1] != 91 or text[pos[b + width - 1]] != 93 or (text[pos[b + width]] == 93) != (r == n - 1):
            return -1, 0
        for w in range(width):
            e = pos[b + w]
            if e <= a:
                return -1, 0
            start[r * width + w] = a
            end[r * width + w] = e
            longest = max(longest, e - a)
            a = e + 1
    return n * width, longest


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
        _copy(out, p, lits, a, size)
        p += size
        if slot >= 0:
            k = k0 + slot
            a = start[k]
            size = end[k + ops[q, 2] - 1] - a
            _copy(out, p, text, a, size)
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
def assemble(text, tlen, n, width, ns, lits, lit_off, lit_len, ops, msg_ch, msg_op0, msg_nop, out, rec_start):
    """The MCAP message records of ``n`` rows into ``out``: for each row, each message of
    the program in order, a record (opcode 0x05, length, channel, sequence 0, log and
    publish time ``ns[row]``) whose JSON is the message's literal runs with the row's numbers
    (tokens of ``text[:tlen]``, which has PAD bytes more) and time stamp in its slots.
    ``rec_start[row·messages + m]``: the record's offset in ``out``. Returns the bytes
    written; -1 if the text does not hold n × width numbers; minus a size that suffices if
    ``out`` is too small (nothing written)."""
    start = np.empty(n * width, np.int64)
    end = np.empty(n * width, np.int64)
    found, longest = _tokens(text, tlen, n, width, start, end)
    if found != n * width or text.shape[0] < tlen + PAD:
        return -1
    nmsg = msg_ch.shape[0]
    per_row = HEADER * nmsg + _bound(ops, 0, ops.shape[0], lit_len, longest)
    if n * per_row + PAD > out.shape[0]:
        return -(n * per_row + PAD)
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
def _splice(text, m, n, width, lits, lit_off, lit_len, ops, out):
    """``n`` items of one template program, comma-separated: item r's slots take row r's
    numbers of ``text[:m]`` (orjson's text of an (n, width) array, PAD bytes more). Returns
    the bytes written, -1 if the text does not hold n × width numbers, or minus a size that
    suffices."""
    start = np.empty(n * width, np.int64)
    end = np.empty(n * width, np.int64)
    found, longest = _tokens(text, m, n, width, start, end)
    if found != n * width or text.shape[0] < m + PAD:
        return -1
    per_item = 1 + _bound(ops, 0, ops.shape[0], lit_len, longest)
    if n * per_item + PAD > out.shape[0]:
        return -(n * per_item + PAD)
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


def _padded(text: bytes) -> np.ndarray:
    """``text`` as uint8 with PAD bytes more (for :func:`_copy`)."""
    buf = np.zeros(len(text) + PAD, np.uint8)
    buf[:len(text)] = np.frombuffer(text, np.uint8)
    return buf


def records(text: bytes, n: int, width: int, ns: np.ndarray, prog: tuple) -> tuple[bytes, np.ndarray]:
    """(the records' bytes, each record's start offset in them and the end) of :func:`assemble`."""
    lits, lit_off, lit_len, ops, msg_ch, msg_op0, msg_nop = prog
    buf = _padded(text)
    ns = np.asarray(ns, np.int64)
    rec = np.empty(n * len(msg_ch) + 1, np.int64)
    out, size = _fill(lambda out: assemble(buf, len(text), n, width, ns, lits, lit_off, lit_len, ops, msg_ch,
                                           msg_op0, msg_nop, out, rec),
                      4 * len(text) + n * (int(lit_len.sum()) + HEADER * len(msg_ch) + 400), "records")
    rec[-1] = size
    return out[:size].tobytes(), rec


def splice(template: bytes, text: bytes, n: int, width: int) -> bytes:
    """The comma-separated items of ``template % row`` for each row of orjson's ``text`` of an
    (n, width) array, the slots taking the row's numbers in order (Python's ``%``, byte for
    byte, without its per-row cost)."""
    lits, lit_off, lit_len, ops, _, _, _ = program(((0, template, tuple(range(width))),))
    buf = _padded(text)
    out, size = _fill(lambda out: _splice(buf, len(text), n, width, lits, lit_off, lit_len, ops, out),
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
    ip = int(a)               # k // scale: a is k/scale rounded, its fraction ≥ 1/scale ≫ ulp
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
    if n * per_item + PAD > out.shape[0]:
        return -(n * per_item + PAD)
    p = 0
    for r in range(n):
        if r > 0:
            out[p] = 44                                  # ,
            p += 1
        for q in range(ops.shape[0]):
            li, slot = ops[q, 0], ops[q, 1]
            a, size = lit_off[li], lit_len[li]
            _copy(out, p, lits, a, size)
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
