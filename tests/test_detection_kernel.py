"""The compiled (numba) detection kernel against the numpy path, bit for bit, and the backend
selection (``COMPANION_KERNEL`` / ``backend=``).

Every output of both backends is compared exactly: ``np.array_equal`` (NaN equal to NaN) and
the raw bit patterns (so a ``-0.0`` against a ``0.0`` counts as a difference), over a few
thousand random tracks mixed with the edge cases the numpy path handles specially. The
equivalence tests skip when numba is not installed; the selection tests always run.
"""

from __future__ import annotations

import zlib

import numpy as np
import pytest

from companion.core import detection
from companion.core.detection import (
    SafetyVolume,
    closest_approach,
    detect_conflicts,
    entry_exit_rows,
    entry_exit_times,
    resolve_backend,
)

OWN_P = np.array([120.0, -40.0, -100.0])
OWN_V = np.array([20.0, 3.0, -1.0])

VOLUMES = {
    "sphere": SafetyVolume(kind="sphere", radius_m=150.0),
    "sphere_equal_margins": SafetyVolume(kind="sphere", radius_m=150.0, horizontal_margin_m=10.0, vertical_margin_m=10.0),
    "spheroid": SafetyVolume(kind="sphere", radius_m=120.0, horizontal_margin_m=15.0, vertical_margin_m=4.0),
    "cylinder": SafetyVolume(kind="cylinder", radius_m=150.0, half_height_m=50.0),
    "cylinder_margins": SafetyVolume(kind="cylinder", radius_m=100, half_height_m=30, horizontal_margin_m=5,
                                     vertical_margin_m=12),  # ints on purpose: must not recompile
}


@pytest.fixture(scope="module")
def numba_kernel():
    """The kernel module (compiled or loaded from cache once); skips without numba."""
    pytest.importorskip("numba")
    assert detection.warm_up("numba") == "numba"
    return detection._kernel_module()


def same(a: np.ndarray, b: np.ndarray) -> bool:
    """Identical arrays: shape, dtype, values (NaN == NaN) and, for floats, every bit."""
    a, b = np.asarray(a), np.asarray(b)
    if a.shape != b.shape or a.dtype != b.dtype:
        return False
    if a.dtype.kind == "f":
        return np.array_equal(a, b, equal_nan=True) and np.array_equal(a.view(np.int64), b.view(np.int64))
    return np.array_equal(a, b)


def scene(n: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """``n`` random tracks (absolute NED) followed by hand-made edge cases relative to OWN_P/V:
    zero relative velocity (inside and outside), zero vertical relative speed, inside now,
    exactly on the surface, exactly tangent paths, perpendicular R and V (R.V = 0, so the CPA
    time is -0.0), a track at the ownship, integer coordinates (exact ties)."""
    rng = np.random.default_rng(seed)
    pos = np.empty((n, 3))
    pos[:, :2] = rng.uniform(-3000.0, 3000.0, (n, 2))
    pos[:, 2] = rng.uniform(-400.0, 100.0, n)
    vel = rng.uniform(-60.0, 60.0, (n, 3))
    vel[: n // 10] = np.round(vel[: n // 10])  # exact ties
    pos[: n // 10] = np.round(pos[: n // 10])
    # relative edge cases
    rel = [
        ([0.0, 0.0, 0.0], [0.0, 0.0, 0.0]),  # at the ownship, no relative motion
        ([50.0, 20.0, 5.0], [0.0, 0.0, 0.0]),  # inside, no relative motion
        ([900.0, -20.0, 5.0], [0.0, 0.0, 0.0]),  # outside, no relative motion
        ([900.0, 0.0, 10.0], [-30.0, 0.0, 0.0]),  # head-on, v_z = 0, inside the slab
        ([900.0, 0.0, 400.0], [-30.0, 0.0, 0.0]),  # v_z = 0 above the slab
        ([0.0, 0.0, 400.0], [0.0, 0.0, -10.0]),  # vertical approach, no horizontal speed
        ([10.0, 10.0, 400.0], [0.0, 0.0, 10.0]),  # vertical, diverging
        ([150.0, 0.0, 0.0], [0.0, 0.0, 0.0]),  # on the sphere's surface, not moving
        ([150.0, -1000.0, 0.0], [0.0, 20.0, 0.0]),  # exactly tangent to the sphere (R.V = 0 at CPA)
        ([-1000.0, 150.0, 0.0], [20.0, 0.0, 0.0]),  # tangent from the other side
        ([0.0, 500.0, 50.0], [0.0, -20.0, 0.0]),  # along the cylinder's top face exactly
        ([300.0, 0.0, 0.0], [0.0, 7.0, 0.0]),  # R perpendicular to V: R.V = 0
        ([0.0, 0.0, 0.0], [10.0, 0.0, 0.0]),  # at the ownship, moving: inside now, leaving
        ([3.0, 4.0, 0.0], [-3.0, -4.0, 0.0]),  # passes through the centre at t = 1 s
        ([1e-300, 0.0, 0.0], [1e-160, 0.0, 0.0]),  # |V|^2 underflows to 0
        ([200.0, 0.0, 0.0], [-1e-170, 0.0, 0.0]),  # -1/|V|^2 overflows: treated as not moving
        ([200.0, 0.0, 30.0], [-10.0, 0.0, 1e-320]),  # subnormal v_z: -1/v_z overflows
    ]
    rp = np.array([p for p, _ in rel])
    rv = np.array([v for _, v in rel])
    pos = np.concatenate([pos, OWN_P + rp])
    vel = np.concatenate([vel, OWN_V + rv])
    return pos, vel


def assert_cpa_same(a, b) -> None:
    for name in ("range_m", "t_cpa_s", "d_cpa_m", "miss_ned", "horizontal_cpa_m", "vertical_cpa_m", "diverging"):
        assert same(getattr(a, name), getattr(b, name)), name


def assert_conflicts_same(a, b) -> None:
    assert_cpa_same(a.cpa, b.cpa)
    for name in ("t_entry_s", "t_exit_s", "threat", "inside"):
        assert same(getattr(a, name), getattr(b, name)), name


# --------------------------------------------------------------------------------------------
# Bit-identical results


@pytest.mark.parametrize("vol", list(VOLUMES), ids=list(VOLUMES))
@pytest.mark.parametrize("lookahead", [0.0, 60.0, 1e6])
@pytest.mark.parametrize("inflate", ["zero", "scalar", "per_track"])
def test_detect_conflicts_bit_identical(numba_kernel, vol, lookahead, inflate):
    pos, vel = scene(3000, seed=zlib.crc32(f"{vol} {lookahead} {inflate}".encode()))
    n = pos.shape[0]
    u = {"zero": 0.0, "scalar": 7.5, "per_track": np.random.default_rng(1).uniform(0.0, 40.0, n)}[inflate]
    args = (OWN_P, OWN_V, pos, vel, VOLUMES[vol], lookahead, u)
    a = detect_conflicts(*args, backend="numpy")
    b = detect_conflicts(*args, backend="numba")
    assert_conflicts_same(a, b)
    if lookahead > 0.0:
        assert a.threat.any() and (~a.threat).any()  # the scene exercises both outcomes


def test_edge_cases_produce_the_interesting_values(numba_kernel):
    """The scene really contains the special cases (so the equality above covers them)."""
    pos, vel = scene(0, seed=0)
    c = detect_conflicts(OWN_P, OWN_V, pos, vel, VOLUMES["sphere"], 60.0, backend="numba")
    assert c.inside[:2].all() and not c.inside[2]
    assert not c.threat[8] and not c.threat[9]  # tangent: no entry
    assert np.signbit(c.cpa.t_cpa_s).sum() == 0  # -0.0 CPA times come out as 0.0, as in numpy


@pytest.mark.parametrize("n", [0, 1, 2, 7, 8, 9, 127, 128, 129, 1000])
def test_small_and_empty_calls(numba_kernel, n):
    pos, vel = scene(n, seed=n)
    pos, vel = pos[:n], vel[:n]
    for vol in VOLUMES.values():
        assert_conflicts_same(detect_conflicts(OWN_P, OWN_V, pos, vel, vol, 30.0, backend="numpy"),
                              detect_conflicts(OWN_P, OWN_V, pos, vel, vol, 30.0, backend="numba"))
    assert_cpa_same(closest_approach(OWN_P, OWN_V, pos, vel, backend="numpy"),
                    closest_approach(OWN_P, OWN_V, pos, vel, backend="numba"))


def test_closest_approach_bit_identical(numba_kernel):
    pos, vel = scene(4000, seed=7)
    assert_cpa_same(closest_approach(OWN_P, OWN_V, pos, vel, backend="numpy"),
                    closest_approach(OWN_P, OWN_V, pos, vel, backend="numba"))


def test_awkward_layouts_give_the_same_bits_without_recompiling(numba_kernel):
    """Fortran-ordered, strided, read-only and list inputs are copied to the kernel's layout."""
    pos, vel = scene(500, seed=3)
    wide = np.zeros((pos.shape[0], 7))
    wide[:, 2:5] = pos
    pos_f = np.asfortranarray(pos)
    vel_ro = vel.copy()
    vel_ro.flags.writeable = False
    own_strided = np.array([[OWN_P[0], 0.0], [OWN_P[1], 0.0], [OWN_P[2], 0.0]])[:, 0]
    u = np.linspace(0.0, 20.0, 2 * pos.shape[0])[::2]
    for p, v in ((wide[:, 2:5], vel_ro), (pos_f, vel.tolist())):
        for vol in VOLUMES.values():
            a = detect_conflicts(own_strided, list(OWN_V), p, v, vol, 45.0, u, backend="numpy")
            b = detect_conflicts(own_strided, list(OWN_V), p, v, vol, 45.0, u, backend="numba")
            assert_conflicts_same(a, b)
    for fn in (numba_kernel.conflicts_kernel, numba_kernel.cpa_kernel, numba_kernel.entry_exit_kernel):
        assert len(fn.signatures) == 1, fn.signatures


@pytest.mark.parametrize("vol", list(VOLUMES), ids=list(VOLUMES))
def test_entry_exit_times_bit_identical(numba_kernel, vol):
    rng = np.random.default_rng(11)
    k, s, n = 6, 3, 400
    rel_p = rng.uniform(-2000.0, 2000.0, (k, s, n, 3))
    rel_v = rng.uniform(-60.0, 60.0, (1, 1, n, 3))  # broadcast: read-only views inside
    rel_v[0, 0, :20] = 0.0
    rel_v[0, 0, 20:40, 2] = 0.0
    t_max = rng.uniform(0.0, 40.0, (k, s, 1))
    t_max[0, 0, 0] = np.inf
    t_max[1, 0, 0] = 0.0
    for tm, u in ((t_max, 12.0), (30.0, rng.uniform(0.0, 30.0, n)), (np.inf, 0.0)):
        a = entry_exit_times(rel_p, rel_v, VOLUMES[vol], tm, u, backend="numpy")
        b = entry_exit_times(rel_p, rel_v, VOLUMES[vol], tm, u, backend="numba")
        assert same(a[0], b[0]) and same(a[1], b[1])


@pytest.mark.parametrize("vol", list(VOLUMES), ids=list(VOLUMES))
def test_entry_exit_rows_bit_identical_and_chunked(numba_kernel, vol, monkeypatch):
    rng = np.random.default_rng(5)
    m = 2500
    block = rng.uniform(-1500.0, 1500.0, (7, m))
    r = block[1:4]  # rows of a larger block: not C-contiguous as a whole
    w = np.ascontiguousarray(rng.uniform(-50.0, 50.0, (3, m)))
    w[:, :30] = 0.0
    w[2, 30:60] = 0.0
    t_max = rng.uniform(0.0, 40.0, m)
    infl = rng.uniform(0.0, 25.0, m)
    monkeypatch.setattr(detection, "_CHUNK", 1000)  # several chunks, one partial
    for tm, u in ((t_max, infl), (25.0, 3.0), (t_max, 0.0)):
        a = entry_exit_rows(r, w, VOLUMES[vol], tm, u, backend="numpy")
        b = entry_exit_rows(r, w, VOLUMES[vol], tm, u, backend="numba")
        assert same(a[0], b[0]) and same(a[1], b[1])


def test_results_are_fresh_arrays(numba_kernel):
    pos, vel = scene(50, seed=2)
    a = detect_conflicts(OWN_P, OWN_V, pos, vel, VOLUMES["cylinder"], 60.0, backend="numba")
    keep = a.t_entry_s.copy(), a.cpa.range_m.copy(), a.threat.copy()
    b = detect_conflicts(OWN_P, OWN_V, pos + 1000.0, vel, VOLUMES["cylinder"], 60.0, backend="numba")
    assert not np.shares_memory(a.t_entry_s, b.t_entry_s) and not np.shares_memory(a.threat, b.threat)
    assert same(keep[0], a.t_entry_s) and same(keep[1], a.cpa.range_m) and same(keep[2], a.threat)
    assert not np.shares_memory(a.cpa.range_m, pos) and not np.shares_memory(a.t_entry_s, detection._NO_ARRAY)


# --------------------------------------------------------------------------------------------
# Errors: the same ValueError from both backends


def _error(backend: str, fn, *args) -> str:
    with pytest.raises(ValueError) as ei:
        fn(*args, backend=backend)
    return str(ei.value)


@pytest.mark.parametrize(
    "case",
    ["nan_pos", "inf_vel", "huge_pos", "sum_overflows", "bad_shape", "bad_own", "bad_inflate", "bad_lookahead"],
)
def test_bad_inputs_raise_the_same_error(numba_kernel, case):
    pos, vel = scene(20, seed=4)
    own_p, own_v, vol, look, u = OWN_P, OWN_V, VOLUMES["cylinder"], 60.0, 0.0
    if case == "nan_pos":
        pos[5, 1] = np.nan
    elif case == "inf_vel":
        vel[7, 2] = np.inf
    elif case == "huge_pos":
        pos[3] = 1e200  # finite, but its square is not
    elif case == "sum_overflows":
        pos[:2] = 7e153  # each |R|^2 finite (~1.5e308), their sum is not
    elif case == "bad_shape":
        pos = pos[:, :2]
    elif case == "bad_own":
        own_p = np.array([0.0, np.inf, 0.0])
    elif case == "bad_inflate":
        u = np.full(pos.shape[0] + 1, 1.0)
    else:
        look = -1.0
    args = (own_p, own_v, pos, vel, vol, look, u)
    msg = _error("numpy", detect_conflicts, *args)
    assert _error("numba", detect_conflicts, *args) == msg
    if case in ("nan_pos", "inf_vel", "huge_pos", "sum_overflows", "bad_shape", "bad_own"):
        assert _error("numba", closest_approach, *args[:4]) == _error("numpy", closest_approach, *args[:4])


def test_entry_exit_rows_non_finite_raises_the_same_error(numba_kernel, monkeypatch):
    monkeypatch.setattr(detection, "_CHUNK", 100)
    r = np.ones((3, 350))
    w = np.ones((3, 350))
    w[1, 260] = np.nan  # in the third chunk
    msgs = {b: _error(b, entry_exit_rows, r, w, VOLUMES["sphere"], 10.0, 0.0) for b in ("numpy", "numba")}
    assert msgs["numpy"] == msgs["numba"] == "rel_vel: non-finite value at index [1, 260]"


# --------------------------------------------------------------------------------------------
# Backend selection (no numba needed)


@pytest.fixture
def fresh_default():
    """Forget the cached default backend before and after the test."""
    detection.default_backend.cache_clear()
    yield
    detection.default_backend.cache_clear()


def test_bad_environment_value_names_the_variable_and_the_choices(monkeypatch, fresh_default):
    monkeypatch.setenv("COMPANION_KERNEL", "cuda")
    with pytest.raises(ValueError) as ei:
        detection.default_backend()
    msg = str(ei.value)
    assert "COMPANION_KERNEL" in msg and "'auto', 'numpy', 'numba'" in msg and "'cuda'" in msg
    assert "\n" not in msg
    with pytest.raises(ValueError, match="COMPANION_KERNEL"):
        detect_conflicts(OWN_P, OWN_V, np.zeros((1, 3)), np.zeros((1, 3)), VOLUMES["sphere"], 10.0)


def test_numba_requested_but_missing(monkeypatch, fresh_default):
    monkeypatch.setattr(detection, "_kernel_module", lambda: None)
    monkeypatch.setenv("COMPANION_KERNEL", "numba")
    with pytest.raises(ImportError) as ei:
        detection.default_backend()
    msg = str(ei.value)
    assert msg.startswith("COMPANION_KERNEL=numba: numba is not importable") and "\n" not in msg
    with pytest.raises(ImportError, match="backend=numba"):
        closest_approach(OWN_P, OWN_V, np.zeros((1, 3)), np.zeros((1, 3)), backend="numba")
    # auto (and unset) fall back to numpy, which then does the work
    for value in ("auto", "", None):
        assert resolve_backend(value) == "numpy"
    monkeypatch.delenv("COMPANION_KERNEL")
    detection.default_backend.cache_clear()
    assert detection.default_backend() == "numpy"
    assert detection.warm_up() == "numpy"
    c = detect_conflicts(OWN_P, OWN_V, OWN_P[None] + [[500.0, 0.0, 0.0]], OWN_V[None] + [[-20.0, 0.0, 0.0]],
                         VOLUMES["sphere"], 60.0)
    assert c.threat[0]


def test_numpy_is_always_available(monkeypatch, fresh_default):
    monkeypatch.setenv("COMPANION_KERNEL", " NumPy ")
    assert detection.default_backend() == "numpy"
    assert detection._kernel(None) is None
    with pytest.raises(ValueError, match="backend: must be one of"):
        entry_exit_rows(np.zeros((3, 1)), np.zeros((3, 1)), VOLUMES["sphere"], 1.0, 0.0, backend="fortran")


def test_auto_prefers_numba_when_importable(numba_kernel, monkeypatch, fresh_default):
    monkeypatch.setenv("COMPANION_KERNEL", "auto")
    assert detection.default_backend() == "numba"
    assert detection._kernel(None) is numba_kernel


def test_kernel_rows_match_detection_layout(numba_kernel):
    """The kernel writes the result block rows detection.py reads."""
    assert (numba_kernel._RANGE, numba_kernel._D, numba_kernel._HCPA, numba_kernel._TCPA, numba_kernel._VCPA,
            numba_kernel._ENTRY, numba_kernel._EXIT, numba_kernel._MISS) == (
        detection._RANGE, detection._D, detection._HCPA, detection._TCPA, detection._VCPA,
        detection._ENTRY, detection._EXIT, detection._MISS)
    assert numba_kernel.ROWS >= detection._MISS + 3


@pytest.mark.slow
@pytest.mark.parametrize("value, needle", [("bogus", "COMPANION_KERNEL"), ("NUMPY", "listening")])
def test_service_names_a_bad_backend_setting_and_starts_with_a_good_one(tmp_path, value: str, needle: str) -> None:
    """``companion`` resolves ``COMPANION_KERNEL`` (and compiles the kernels) before it opens the
    link: a bad value is a one-line error naming the variable and exit 1, not a traceback in the
    first decision cycle; a good one (case-insensitive) starts."""
    import os
    import subprocess
    import sys

    cfg = tmp_path / "companion.yaml"
    cfg.write_text(f"mission: {{state_file: {tmp_path / 'state.json'}}}\n")
    env = dict(os.environ, COMPANION_KERNEL=value)
    proc = subprocess.Popen([sys.executable, "-m", "companion", "--config", str(cfg), "--connect", "udpin:127.0.0.1:0"],
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, env=env)
    lines: list[str] = []
    try:
        assert proc.stdout is not None
        for line in proc.stdout:  # until it exits, or says it is listening (a first compile can take seconds)
            lines.append(line)
            if "listening" in line:
                break
    finally:
        if proc.poll() is None:
            proc.terminate()
        rest, _ = proc.communicate(timeout=60)
    out = "".join(lines) + (rest or "")
    if value == "bogus":
        assert proc.returncode == 1, out
        assert "Traceback" not in out and needle in out and "'numpy'" in out, out
    else:
        assert needle in out and "detection backend" in out, out


def test_compiled_box_pairs_select_exactly_the_numpy_box_test(numba_kernel):
    """The planner's segment/track box test (compiled) against the whole-array expression,
    on random pairs with many near the box edges and some NaN velocities (never selected)."""
    rng = np.random.default_rng(11)
    U, N = 37, 53
    t0, dur = rng.uniform(0, 60, U), rng.uniform(0.5, 20, U)
    p0, v = rng.uniform(-2000, 2000, (3, U)), rng.uniform(-30, 30, (3, U))
    pc, vc = rng.uniform(-2000, 2000, (3, N)), rng.uniform(-40, 40, (3, N))
    vc[:, 5] = np.nan
    ext = tuple(rng.uniform(100, 1500, N) for _ in range(3))
    want = np.ones((U, N), bool)
    for ax in range(3):
        r0 = (vc[ax][None, :] * t0[:, None] + pc[ax][None, :]) - p0[ax][:, None]
        r1 = (vc[ax][None, :] - v[ax][:, None]) * dur[:, None] + r0
        want &= (np.minimum(r0, r1) < ext[ax][None, :]) & (np.maximum(r0, r1) > -ext[ax][None, :])
    seg, n = np.empty(U * N, np.intp), np.empty(U * N, np.intp)
    for a0, a1 in ((0, 1), (1, 0)):
        q = detection.compiled_box_pairs(t0, dur, p0, v, pc, vc, ext, a0, a1, seg, n, backend="numba")
        u_w, n_w = np.nonzero(want)  # C order of (segment, track)
        assert q == u_w.size > 0
        assert np.array_equal(seg[:q], u_w) and np.array_equal(n[:q], n_w)
    assert detection.compiled_box_pairs(t0, dur, p0, v, pc, vc, ext, 0, 1, seg, n, backend="numpy") is None
