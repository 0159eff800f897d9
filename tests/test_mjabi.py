"""What the kernel assumes of MuJoCo's binary layout (hemob_mj.engine.mjabi), and the numba cache
keyed on all of hemob's compiled sources (hemob_mj.jitcache)."""
from __future__ import annotations

import ctypes

import mujoco
import numpy as np
import pytest

from hemob_mj import jitcache
from hemob_mj.jitcache import numba_module
from hemob_mj.engine.sim import Protocol, Simulation
from hemob_mj.physics.terrain import Terrain, preset_scenario
from hemob_mj.inputs.vehicle import load_vehicle

# the kernel's own: what it assumes of MuJoCo, and numba's cache of it. mjabi is numba code: where
# numba is not installed it cannot be imported, and the marker skips the file's tests
pytestmark = pytest.mark.kernel
if numba_module() is not None:
    from hemob_mj import mjabi

V = load_vehicle()
PAGE = 4096          # bytes, a memory page


@pytest.fixture(scope="module")
def sim():
    s = Simulation(V, Terrain(preset_scenario("soil", seed=0)), "optimized", Protocol("speed", 8.0))
    s.run_steps(50)
    return s


def test_the_library_is_the_bindings_instance_with_its_entry_points():
    lib = mjabi.library()
    assert lib.mj_version() == mujoco.mj_version()
    f1, f2 = mjabi.mujoco_steps()
    assert f1.addr and f2.addr and f1.addr != f2.addr
    assert f1.addr == ctypes.cast(lib.mj_step1, ctypes.c_void_p).value
    assert mjabi.timer_callback_address() != 0


def test_offsets_read_what_the_bindings_show_on_another_data(sim):
    """The offsets found on one mjData read, on another mjData of the model stepped to a
    different state, exactly what the public bindings show there."""
    m = sim.model
    f, t, tm = sim._koffsets
    from mujoco.introspect import structs
    names = [x.name for x in structs.STRUCTS["mjData"].fields]
    assert f - t == 8 * (names.index("efc_force") - names.index("efc_type"))   # the bindings' own layout
    d = mujoco.MjData(m)
    d.qvel[:] = 0.01
    for _ in range(20):
        mujoco.mj_step(m, d)
    base = mjabi.address(d)
    assert d.nefc > 0
    assert ctypes.c_uint64.from_address(base + f).value == d.efc_force.ctypes.data
    assert ctypes.c_uint64.from_address(base + t).value == d.efc_type.ctypes.data
    assert ctypes.c_double.from_address(base + tm).value == d.time != 0.0
    off = mjabi.disableflags_offset(m)
    assert ctypes.c_int32.from_address(mjabi.address(m) + off).value == m.opt.disableflags
    woff, n = mjabi.warning_offset(d)
    assert n == len(d.warning)
    d.warning[3].number = 7
    assert ctypes.c_int32.from_address(base + woff + mjabi.WARNING_STRIDE * 3).value == 7


def test_a_layout_mismatch_is_one_line_naming_the_version(sim, monkeypatch):
    monkeypatch.setattr(mjabi, "_CHECKED", False)
    f, t, tm = sim._koffsets
    good = (f, t, tm), sim._kflagoff, mjabi.warning_offset(sim.data)
    mjabi.check(sim.model, sim.data, *good)                  # as found: passes
    for bad in (((f + 8, t, tm), good[1], good[2]), ((f, t - 8, tm), good[1], good[2]), ((f, t, tm + 8), good[1], good[2]),
                (good[0], good[1] + 4, good[2]), (good[0], good[1], (good[2][0] + 4, good[2][1]))):
        monkeypatch.setattr(mjabi, "_CHECKED", False)
        with pytest.raises(mjabi.MujocoLayoutError) as e:
            mjabi.check(sim.model, sim.data, *bad)
        msg = str(e.value)
        assert "\n" not in msg and f"MuJoCo {mujoco.__version__}" in msg


def test_the_kernels_constants_are_mujocos():
    assert int(mujoco.mjtConstraint.mjCNSTR_FRICTION_DOF) == mjabi.FRICTION_DOF
    d = mujoco.MjData(mujoco.MjModel.from_xml_string("<mujoco/>"))
    assert d.warning.number.strides == (mjabi.WARNING_STRIDE,)


def test_numbas_cache_of_hemob_is_keyed_on_every_compiled_module(tmp_path):
    """An edit of any module that uses numba changes the stamp every hemob function is
    cached under; the locator serves hemob's files only."""
    from hemob_mj import kernel
    a, b, c = tmp_path / "a.py", tmp_path / "b.py", tmp_path / "c.py"
    a.write_text("import numba\nfrom .c import *\n")      # c's constants are frozen into a's code
    b.write_text("from numba import njit\nx = 1\n")
    c.write_text("import numpy\nX = 1\n")
    (tmp_path / "d.py").write_text("import numpy\n")        # neither compiled nor imported by compiled code
    files = jitcache.compiled_sources([tmp_path])
    assert [f.name for f in files] == ["a.py", "b.py", "c.py"]
    s0 = jitcache.stamp_of(files)
    c.write_text("import numpy\nX = 2\n")
    assert jitcache.stamp_of(files) != s0
    names = {f.name for f in jitcache.compiled_sources()}
    assert {"kernel.py", "mjabi.py", "kstate.py", "tire.py", "adaptive.py"} <= names
    loc = jitcache.HemobLocator.from_function(kernel.advance.py_func, kernel.__file__)
    assert loc.get_source_stamp() == ("hemob", jitcache.stamp())
    assert jitcache.HemobLocator.from_function(np.sum, np.__file__) is None
    import numba.core.config as cfg
    assert cfg.CACHE_LOCATOR_CLASSES.split(",")[0] == jitcache.NAME


def test_the_efc_offsets_hold_where_contacts_come_first_in_the_arena(sim):
    """The struct's layout, not a coincidence of one state: with contacts (allocated in the
    arena before the constraint rows) the efc_type pointer is not the arena's start, which
    it equals without them, and the offsets found on the simulation still read efc_type and
    efc_force."""
    m = mujoco.MjModel.from_xml_string(
        '<mujoco><worldbody><geom type="plane" size="5 5 .1"/>'
        '<body pos="0 0 .09"><freejoint/><geom type="box" size=".1 .1 .1"/></body></worldbody></mujoco>')
    d = mujoco.MjData(m)
    mujoco.mj_forward(m, d)
    f, t, _ = sim._koffsets
    base = mjabi.address(d)
    assert d.ncon > 0 and d.nefc > 0
    assert ctypes.c_uint64.from_address(base + t).value == d.efc_type.ctypes.data
    assert ctypes.c_uint64.from_address(base + f).value == d.efc_force.ctypes.data
    # what a first match alone could have taken: a pointer equal to efc_type's address in
    # another state (the arena's start, without contacts)
    d0 = mujoco.MjData(sim.model)
    mujoco.mj_forward(sim.model, d0)
    words = np.frombuffer(ctypes.string_at(mjabi.address(d0), t + 8), dtype=np.uint64)
    others = [8 * int(i) for i in np.flatnonzero(words == np.uint64(d0.efc_type.ctypes.data)) if 8 * int(i) != t]
    for o in others:
        assert ctypes.c_uint64.from_address(base + o).value != d.efc_type.ctypes.data


def test_the_layout_search_never_reads_past_the_page_of_what_it_finds(sim, monkeypatch):
    """mjModel's opt.disableflags and mjData's pointers are found by reading the structs from
    their start; a read never goes past the end of the memory page that holds the field
    found (that page is mapped, as the struct spans it; the next need not be). A 64 kB read
    from mjModel's start once ran into an unmapped page: a SIGSEGV in one run in a few."""
    reads = []
    real = ctypes.string_at

    def string_at(addr, n=-1):
        reads.append((int(addr), int(n)))
        return real(addr, n)
    monkeypatch.setattr(mjabi.ctypes, "string_at", string_at)
    m, d = sim.model, mujoco.MjData(sim.model)
    off = mjabi.disableflags_offset(m)
    base = mjabi.address(m)
    assert ctypes.c_int32.from_address(base + off).value == m.opt.disableflags
    page_end = (base + off) // PAGE * PAGE + PAGE
    assert reads and all(a >= base and a + n <= page_end for a, n in reads), (reads, page_end - base)
    reads.clear()
    mjabi.struct_offsets(m, d)
    base = mjabi.address(d)
    first = [(a, n) for a, n in reads if a >= base and n < PAGE + 1]     # the page-by-page search
    assert first and all((a + n) % PAGE == 0 for a, n in first[:-1])
