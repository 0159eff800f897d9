"""What hemob depends on of MuJoCo's binary layout, in one module, checked at start-up.

The compiled kernel (:mod:`hemob_mj.engine.kernel`) calls MuJoCo's C functions and reads a few
fields of ``mjModel``/``mjData`` by address, where the Python bindings would cost a
Python call a step. Everything it assumes about the library and its structs is here:

- the library the ``mujoco`` package loaded, and its entry points ``mj_step1``,
  ``mj_step2`` and the global ``mjcb_time``;
- the byte offsets in ``mjData`` of ``efc_force``, ``efc_type`` (pointers into the arena)
  and ``time``, in ``mjModel`` of ``opt.disableflags``, and of ``mjData.warning``'s counts
  (``mjWarningStat``: two ``int`` a warning);
- the field types the kernel reads there (``mjtNum`` double, ``int`` int32, pointers 8 bytes)
  and the constraint type ``mjCNSTR_FRICTION_DOF``.

No header layout is assumed: the offsets are found by matching addresses and sentinel
values written through the public bindings, then checked (:func:`check`) on a second
``mjData`` of the model, against values read through the bindings. A mismatch is one line,
:class:`MujocoLayoutError`, naming the MuJoCo version. Only this module reads the bindings'
``_address`` of a model or data (:func:`address`).
"""
from __future__ import annotations

import ctypes
import os
import sys

import numba
import numpy as np
from numba import types
from numba.core import cgutils
from numba.extending import intrinsic

FRICTION_DOF = 1      # mjtConstraint.mjCNSTR_FRICTION_DOF, as the kernel compares it (checked)
WARNING_STRIDE = 8    # bytes between two mjWarningStat.number (checked)
SUPPORTED = "mujoco>=4.0.1,<4.2"


class MujocoLayoutError(RuntimeError):
    """MuJoCo's library or binary layout is not what hemob's kernel reads."""


def _version() -> str:
    import mujoco
    return getattr(mujoco, "__version__", "?")


def _fail(what: str):
    raise MujocoLayoutError(f"hemob: MuJoCo {_version()} is not supported by the compiled kernel: {what} "
                            f"(tested: {SUPPORTED}; install one of those)")


def address(obj) -> int:
    """The address of an ``MjModel``'s or ``MjData``'s C struct."""
    return int(obj._address)


# ------------------------------------------------------------------ the library and its entry points
_CDLL = None
_STEPS = None
_STEP_SIG = types.void(types.intp, types.intp)


def library() -> ctypes.CDLL:
    """The libmujoco that the ``mujoco`` package loaded (dlopen hands back the loaded one):
    the file named for the version beside the package, else by its soname. Checked: it
    exports the entry points, reports the bindings' version, and holds the callback that
    the bindings install (so it is the same instance, not a second copy)."""
    global _CDLL
    if _CDLL is None:
        import mujoco
        v = _version()
        here = os.path.dirname(mujoco.__file__)
        names = {"darwin": [f"libmujoco.{v}.dylib"], "win32": ["mujoco.dll"]}.get(sys.platform,
                                                                              [f"libmujoco.so.{v}"])
        lib = None
        for name in [os.path.join(here, n) for n in names] + names:
            try:
                lib = ctypes.CDLL(name)
                break
            except OSError:
                continue
        if lib is None:
            _fail(f"libmujoco ({', '.join(names)}) not found beside the mujoco package")
        for fn in ("mj_step1", "mj_step2", "mj_version"):
            if not hasattr(lib, fn):
                _fail(f"libmujoco has no entry point {fn}")
        lib.mj_version.restype = ctypes.c_int
        if lib.mj_version() != mujoco.mj_version():
            _fail(f"the library found reports version {lib.mj_version()}, the bindings {mujoco.mj_version()}")
        _same_instance(lib)
        _CDLL = lib
    return _CDLL


def _same_instance(lib) -> None:
    """The library's ``mjcb_control`` follows a callback set through the bindings."""
    import mujoco
    try:
        slot = ctypes.c_void_p.in_dll(lib, "mjcb_control")
    except ValueError:
        _fail("libmujoco has no global mjcb_control")
    old = mujoco.get_mjcb_control()
    try:
        mujoco.set_mjcb_control(None)
        off = slot.value
        mujoco.set_mjcb_control(lambda m, d: None)
        on = slot.value
    finally:
        mujoco.set_mjcb_control(old)
    if off or not on:
        _fail("the libmujoco found is not the instance the bindings use")


class CFunction(types.WrapperAddressProtocol):
    """A C function of libmujoco, ``void f(const mjModel*, mjData*)``, passed to the kernel
    as an argument (a run-time address, so the compiled kernel stays cacheable)."""

    def __init__(self, lib, name):
        self.addr = ctypes.cast(getattr(lib, name), ctypes.c_void_p).value
        self.name = name

    def __wrapper_address__(self):
        return self.addr

    def signature(self):
        return _STEP_SIG


def mujoco_steps():
    """(mj_step1, mj_step2) of the libmujoco that the ``mujoco`` package loaded."""
    global _STEPS
    if _STEPS is None:
        lib = library()
        _STEPS = (CFunction(lib, "mj_step1"), CFunction(lib, "mj_step2"))
    return _STEPS


def timer_callback_address() -> int:
    """Address of libmujoco's global ``mjcb_time``, or 0 where it cannot be found. The
    ``mujoco`` bindings install a clock there for the whole process, so that MuJoCo times
    each stage of every step (mjData.timer): about 20 clock reads, 0.6 µs of a 7.5 µs step."""
    try:
        return ctypes.addressof(ctypes.c_void_p.in_dll(library(), "mjcb_time"))
    except (ValueError, OSError, MujocoLayoutError):
        return 0


# ------------------------------------------------------------------ struct offsets
def _words(base: int, n: int) -> np.ndarray:
    return np.frombuffer(ctypes.string_at(base, n), dtype=np.uint64)


PAGE = 4096     # bytes: memory is mapped a page at a time (a read of a fixed length from a
                # struct's start can run past its allocation into an unmapped page, as the
                # process's memory layout falls: a SIGSEGV now and then)


def struct_offsets(model, data) -> tuple[int, int, int]:
    """Byte offsets in mjData of ``efc_force``, ``efc_type`` (pointers into the arena, which
    move as constraints come and go) and ``time``: found by matching addresses and a
    sentinel value, so nothing depends on a header's layout. Runs mj_forward on ``data``.

    Where an array is empty its pointer can equal the next array's, so every struct word
    that holds an efc array's address is a candidate, and only the one that holds it in
    other states too (a second mjData of the model, at its default state and after a few
    steps, with other constraint counts) is kept."""
    import mujoco
    mujoco.mj_forward(model, data)
    base = address(data)
    want = {"qpos": data.qpos.ctypes.data}
    if data.nefc == 0:
        _fail("no constraint rows to locate mjData.efc_force")
    want["efc_force"] = data.efc_force.ctypes.data
    want["efc_type"] = data.efc_type.ctypes.data
    found: dict[str, int] = {}
    off = 0
    # page by page from the struct's start, each read ending at a page boundary: the words
    # sought lie in the struct, so every page read holds part of it and is mapped (a read of
    # a page's length from the struct's start could run past its allocation into an
    # unmapped page, as the process's memory layout falls)
    while len(found) < 3 and off < 64 * 2**20:
        n = PAGE - (base + off) % PAGE
        buf = _words(base + off, n)
        for name, addr in want.items():
            if name not in found:
                hit = np.flatnonzero(buf == np.uint64(addr))
                if hit.size:
                    found[name] = off + 8 * int(hit[0])
        off += n
    if len(found) < 3:
        _fail("cannot locate the efc pointers in mjData")
    # the candidates: words up to the run of pointer fields from efc_type to efc_force past
    # the first matches (by mujoco.introspect; the struct goes on beyond efc_force)
    run = _pointers_between("efc_type", "efc_force")
    limit = max(found.values()) + 8 * ((run or 0) + 1)
    words = _words(base, limit)
    cands = {k: set((8 * np.flatnonzero(words == np.uint64(want[k]))).tolist()) for k in ("efc_force", "efc_type")}
    other = mujoco.MjData(model)
    for steps in (0, 5, 20):
        for _ in range(steps):
            mujoco.mj_step(model, other)
        mujoco.mj_forward(model, other)
        if other.nefc == 0:
            continue
        w = _words(address(other), limit)
        for k, arr in (("efc_force", other.efc_force), ("efc_type", other.efc_type)):
            cands[k] = {c for c in cands[k] if w[c // 8] == np.uint64(arr.ctypes.data)}
    if run is not None and any(len(c) > 1 for c in cands.values()):
        # still several: the bindings' description of mjData (mujoco.introspect) places
        # efc_type a run of pointer fields before efc_force
        pairs = [(t, f) for t in cands["efc_type"] for f in cands["efc_force"] if f - t == 8 * run]
        cands = {"efc_type": {t for t, _ in pairs}, "efc_force": {f for _, f in pairs}}
    if any(len(c) != 1 for c in cands.values()):
        _fail("cannot tell mjData.efc_force/efc_type from the pointers beside them")
    t0 = data.time
    sentinel = 8.765432101234567e5
    data.time = sentinel
    raw = np.frombuffer(ctypes.string_at(base, found["qpos"]), dtype=np.float64, count=found["qpos"] // 8)
    hit = np.flatnonzero(raw == sentinel)
    data.time = t0
    if hit.size != 1:
        _fail("cannot locate mjData.time")
    return cands["efc_force"].pop(), cands["efc_type"].pop(), 8 * int(hit[0])


def _pointers_between(first: str, last: str) -> int | None:
    """How many fields mjData has from ``first`` to ``last`` (the fields' count between their
    offsets, 8 bytes each) where all of them are pointers, by mujoco.introspect; else None."""
    try:
        from mujoco.introspect import ast_nodes, structs
        fields = structs.STRUCTS["mjData"].fields
        names = [f.name for f in fields]
        i, j = names.index(first), names.index(last)
    except (ImportError, KeyError, ValueError, AttributeError):
        return None
    if i > j or not all(isinstance(f.type, ast_nodes.PointerType) for f in fields[i:j]):
        return None
    return j - i


def disableflags_offset(model) -> int:
    """Byte offset in mjModel of ``opt.disableflags``, found with a sentinel value (so that
    nothing depends on a header's layout): the collision gate sets mjDSBL_CONTACT there
    while no body can touch the terrain."""
    base = address(model)
    old = model.opt.disableflags
    hits = None
    for sentinel in (0x2A5C3E71, 0x1B3D5F17):
        model.opt.disableflags = sentinel
        # page by page from the struct's start, up to the first page that holds the sentinel
        # (the field lies in the struct, so every page read holds part of it and is mapped)
        now, off = set(), 0
        while not now and off < 1 << 16:
            n = PAGE - (base + off) % PAGE
            raw = np.frombuffer(ctypes.string_at(base + off, n), dtype=np.int32)
            now = {off // 4 + int(i) for i in np.flatnonzero(raw == sentinel)}
            off += n
        hits = now if hits is None else hits & now
    model.opt.disableflags = old
    if hits is None or len(hits) != 1:
        _fail("cannot locate mjModel.opt.disableflags")
    return 4 * hits.pop()


def warning_offset(data) -> tuple[int, int]:
    """(byte offset in mjData of warning[0].number, the number of warnings), the counts an
    int32 every WARNING_STRIDE bytes; (0, 0) where the bindings show another stride."""
    warn = data.warning.number
    if warn.strides != (WARNING_STRIDE,):
        return 0, 0
    return warn.ctypes.data - address(data), len(warn)


def _read(addr: int, ctype):
    return ctype.from_address(addr).value


_CHECKED = False


def check(model, data, offsets, flags_off: int, warn: tuple[int, int]) -> None:
    """Start-up check of what the kernel will read: the offsets found on ``data`` give, on
    ``data`` and on a second mjData of ``model`` after mj_forward, the values the bindings
    show (the efc arrays' addresses, time, disableflags, the warning counts); the constant
    FRICTION_DOF is MuJoCo's; the entry points are found. Once per process (the layout is
    the library's); raises MujocoLayoutError on any mismatch."""
    global _CHECKED
    import mujoco
    if _CHECKED:
        return
    if int(mujoco.mjtConstraint.mjCNSTR_FRICTION_DOF) != FRICTION_DOF:
        _fail("mjCNSTR_FRICTION_DOF changed")
    if ctypes.sizeof(ctypes.c_void_p) != 8:
        _fail("the kernel reads 8-byte pointers")
    mujoco_steps()
    off_force, off_type, off_time = offsets
    run = _pointers_between("efc_type", "efc_force")
    if run is not None and off_force - off_type != 8 * run:
        _fail("mjData.efc_type/efc_force are not where mujoco.introspect places them")
    other = mujoco.MjData(model)
    other.time = 0.1234567890123
    for j, w in enumerate(other.warning):
        w.number = 1000 + j               # sentinels: counts that a neighbouring field cannot show
    mujoco.mj_forward(model, other)
    for d in (data, other):
        base = address(d)
        if d.nefc and (_read(base + off_force, ctypes.c_uint64) != d.efc_force.ctypes.data
                       or _read(base + off_type, ctypes.c_uint64) != d.efc_type.ctypes.data):
            _fail("mjData.efc_force/efc_type are not where they were found")
        if _read(base + off_time, ctypes.c_double) != d.time:
            _fail("mjData.time is not where it was found")
        off_warn, nwarn = warn
        if nwarn and [_read(base + off_warn + WARNING_STRIDE * j, ctypes.c_int32) for j in range(nwarn)] != \
                [int(w.number) for w in d.warning]:
            _fail("mjData.warning counts are not where they were found")
    if _read(address(model) + flags_off, ctypes.c_int32) != int(model.opt.disableflags):
        _fail("mjModel.opt.disableflags is not where it was found")
    _CHECKED = True


# ------------------------------------------------------------------ the kernel's reads (compiled)
@intrinsic
def _voidptr(typingctx, addr):
    """An integer address as a void pointer (for numba.carray)."""
    sig = types.voidptr(types.intp)

    def codegen(context, builder, signature, args):
        return builder.inttoptr(args[0], cgutils.voidptr_t)
    return sig, codegen


@numba.njit(cache=True, inline="always")
def int32_at(addr, n):
    """``n`` int32 from ``addr`` (mjModel.opt.disableflags, mjData.warning's counts)."""
    return numba.carray(_voidptr(addr), (n,), np.int32)


@numba.njit(cache=True, inline="always")
def int64_at(addr):
    """One int64 at ``addr`` (a pointer slot: mjcb_time)."""
    return numba.carray(_voidptr(addr), (1,), np.int64)


@numba.njit(cache=True, inline="always")
def float64_at(addr):
    """One double at ``addr`` (mjData.time)."""
    return numba.carray(_voidptr(addr), (1,), np.float64)


@numba.njit(cache=True, inline="always")
def efc_force(d_addr, off, n):
    """The first ``n`` rows of mjData.efc_force (its pointer at byte ``off``)."""
    return numba.carray(_voidptr(numba.carray(_voidptr(d_addr + off), (1,), np.int64)[0]), (n,), np.float64)


@numba.njit(cache=True, inline="always")
def efc_type(d_addr, off, n):
    """The first ``n`` rows of mjData.efc_type (its pointer at byte ``off``)."""
    return numba.carray(_voidptr(numba.carray(_voidptr(d_addr + off), (1,), np.int64)[0]), (n,), np.int32)
