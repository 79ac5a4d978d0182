"""The interpolation's speed paths give the same numbers as the plain ones.

Compiled frame Functions (opt-in, ``VIDEOMOCAP_COMPILE``) against casadi's
virtual machine, the per-process B-spline cache, the default worker count.
Nothing here is timed (speed figures: ``benchmarks/interpolation.py``).
"""

import os
import shutil

import numpy as np
import pytest

from solvers.interpolation import bspline, framemodel
from solvers.interpolation import problem as pr
from solvers.interpolation.solve import default_workers


def _frame_inputs(fn, n, seed=0):
    rng = np.random.default_rng(seed)
    from solvers.interpolation import dynamics_link
    from solvers.skeleton import default_bone_lengths
    L = default_bone_lengths(1.7)
    z = np.zeros((fn.size1_in(0), n))
    z[:37] = rng.normal(size=(37, n)) * 0.3
    z[37:74] = rng.normal(size=(37, n))
    z[74:111] = rng.normal(size=(37, n)) * 3
    z[111:] = rng.uniform(size=(fn.size1_in(0) - 111, n)) * 0.1
    cam = framemodel.camera_vector(np.eye(3), [0, 0, 5.0], 900.0, [320, 240])
    sole = [0.07, 0.02, 0.02, framemodel.TOE_TIP_FRACTION]
    return [z, L, dynamics_link.body_parameters(L, 65.0), sole, 0.8, 65.0 * 9.81,
            np.repeat(cam[:, None], n, axis=1)]


@pytest.mark.skipif(shutil.which(os.environ.get("CC") or "cc") is None, reason="no C compiler")
def test_compiled_frame_functions_equal_the_virtual_machine(tmp_path, monkeypatch):
    monkeypatch.setenv("VIDEOMOCAP_CACHE_DIR", str(tmp_path))
    ff = framemodel.frame_functions(())
    for name, fn in (("values", ff.values), ("jacobians", ff.jacobians)):
        # -O0: the agreement does not depend on the optimisation, and it compiles in seconds
        compiled = framemodel.compiled_function(fn, f"test-{name}", "-O0")
        assert compiled.n_out() == fn.n_out()
        args = _frame_inputs(fn, 3)
        vm = fn.map(3, "serial")(*args)
        cg = compiled.map(3, "serial")(*args)
        for a, b in zip(vm, cg):
            assert np.allclose(np.asarray(a), np.asarray(b), rtol=1e-12, atol=1e-9)
        # second time from the cache folder, no compiler run
        assert framemodel.compiled_function(fn, f"test-{name}", "-O0").n_out() == fn.n_out()
    assert len(list(tmp_path.glob("test-*.so"))) == 2


def test_compiling_without_a_compiler_says_so(tmp_path, monkeypatch):
    monkeypatch.setenv("VIDEOMOCAP_CACHE_DIR", str(tmp_path))
    with pytest.raises(RuntimeError, match="VIDEOMOCAP_COMPILE: no C compiler"):
        framemodel.compiled_function(framemodel.frame_functions(()).values, "x", "-O0",
                                     compiler="no-such-compiler-here")


def test_compile_flags_from_the_environment(monkeypatch):
    for value, flags in (("", None), ("0", None), ("1", "-O1"), ("-O2", "-O2"), ("yes", "-O1")):
        monkeypatch.setenv("VIDEOMOCAP_COMPILE", value)
        assert framemodel.compile_flags() == flags
    monkeypatch.delenv("VIDEOMOCAP_COMPILE")
    assert framemodel.compile_flags() is None


def test_bspline_bases_are_shared_and_read_only():
    knots = bspline.knot_vector(20, 2.0)
    a = bspline.basis_from_knots(knots, 20, 1 / 30)
    b = bspline.basis_from_knots(knots.copy(), 20, 1 / 30)
    assert all(x is y for x, y in zip(a, b))              # computed once per process
    with pytest.raises(ValueError):
        a[0][0, 0] = 2.0                                   # shared: nobody may write into them
    other = bspline.basis_from_knots(knots, 20, 1 / 15)
    assert np.allclose(other[1], 0.5 * a[1]) and np.allclose(other[2], 0.25 * a[2])


def test_default_workers():
    s = pr.Settings()
    cores = os.cpu_count() or 1
    assert default_workers(1, s) == 1
    assert default_workers(2 * cores, s) == (2 * cores if cores > 1 else 1)
    assert default_workers(2 * cores + 1, s) == cores
    assert default_workers(5, pr.Settings(workers=2)) == 2
    assert default_workers(1, pr.Settings(workers=4)) == 1


def test_threaded_frame_map_equals_the_serial_one():
    """The frames split over threads give the serial map's numbers exactly."""
    fn = framemodel.frame_functions(()).jacobians
    n = 7
    args = _frame_inputs(fn, n, seed=3)
    consts = range(1, 6)
    try:
        framemodel.set_map_threads(1)
        serial = framemodel.mapped(fn, n, consts)
        framemodel.set_map_threads(3)
        threaded = framemodel.mapped(fn, n, consts)
        off = framemodel.mapped(fn, n, consts, threads=False)
    finally:
        framemodel.set_map_threads(None)
    a = [np.asarray(v) for v in serial.call(args)]
    b = [np.asarray(v) for v in threaded.call(args)]
    c = [np.asarray(v) for v in off.call(args)]
    assert len(a) == fn.n_out()
    for x, y, w in zip(a, b, c):
        assert np.array_equal(x, y) and np.array_equal(x, w)


def test_map_threads_setting():
    try:
        framemodel.set_map_threads(2)
        assert framemodel.map_threads() == 2
        framemodel.set_map_threads(None)
        assert 1 <= framemodel.map_threads() <= 8
        with pytest.raises(ValueError, match="map threads"):
            framemodel.set_map_threads(0)
    finally:
        framemodel.set_map_threads(None)


def test_window_maps_equal_the_spline_basis():
    """The per-frame dz/dx products reproduce the chain rule entry by entry."""
    from solvers.interpolation.layout import Layout
    from solvers.interpolation.oracle import Oracle
    from test_interpolation import make_scene  # tests/solvers is on sys.path
    _, capture, _, kr = make_scene()
    prob = pr.build_problem(capture, kr, "athlete")
    seg = prob.segment(0)
    orc = Oracle(prob, seg, Layout(seg, prob.dt, prob.settings))
    lay = orc.lay
    Jz = np.random.default_rng(0).normal(size=(seg.n, 5, lay.nz))
    want = np.zeros((seg.n, 5, lay.win_x.shape[1]))
    want_q = np.zeros((seg.n, 5, lay.W_ctrl))
    for t in range(seg.n):
        for c in range(lay.W_ctrl):
            d = lay.w_dof[t, c]
            want[t, :, c] = sum(Jz[t, :, s * 37 + d] * lay.w_b[s][t, c] for s in range(3))
            want_q[t, :, c] = Jz[t, :, d] * lay.w_b[0][t, c]
        want[t, :, lay.W_ctrl:] = Jz[t][:, lay.f_zloc]
    assert np.allclose(orc._z_to_window(Jz), want, rtol=0, atol=1e-12)
    assert np.allclose(orc._q_to_window(Jz[:, :, :37]), want_q, rtol=0, atol=1e-12)


def _oracle_at_start(segment=1, **settings):
    from solvers.interpolation.layout import Layout, initial_guess
    from solvers.interpolation.oracle import Oracle
    from solvers.interpolation.transcription import initial_forces
    from test_interpolation import make_scene  # tests/solvers is on sys.path
    _, capture, _, kr = make_scene(keyframes=5)
    prob = pr.build_problem(capture, kr, "athlete", pr.Settings(**settings))
    seg = prob.segment(segment)
    lay = Layout(seg, prob.dt, prob.settings)
    orc = Oracle(prob, seg, lay)
    x = initial_guess(prob, seg, lay)
    initial_forces(orc, x)
    return orc, x + np.random.default_rng(0).normal(size=x.size) * 1e-3


def _whole_window_hessian(orc, x, lam_f, lam_g):
    """The Gauss-Newton Hessian summed over whole windows, as before the pattern-only sums."""
    from solvers.interpolation.oracle import CONTACT_SCALE
    c = orc.evaluate(x, True)
    n, Wc = orc.n, orc.lay.W_ctrl
    Ju = orc._z_to_window(c["J_u"] * np.sqrt(orc.u_w)[None, :, None])
    Ju *= np.sqrt(2.0 * orc.w_torque * lam_f)
    H = np.matmul(Ju.transpose(0, 2, 1), Ju)
    Jp = orc._q_to_window(c["J_proj"])
    wimg = lam_f * np.repeat(c["img_w"], 2, axis=1)
    H[:, :Wc, :Wc] += np.matmul(Jp.transpose(0, 2, 1), wimg[:, :, None] * Jp)
    Hq = None
    if orc.image_curvature:
        Hq = orc._image_curvature(c, lam_f)
    if orc.contact_curvature:
        lamP = orc._contact_lambda(x, c, CONTACT_SCALE * lam_g[6 * n:6 * n + orc.n_contact])
        Hc = orc._point_hessian(c, lamP)
        Hq = Hc if Hq is None else Hq + Hc
    if Hq is not None:
        T0 = orc._q_window_map()
        H[:, :Wc, :Wc] += np.matmul(T0.transpose(0, 2, 1), np.matmul(Hq, T0))
    data = np.bincount(orc.h_pos, weights=H[orc.h_t, orc.h_a, orc.h_b], minlength=orc.H_sp.nnz)
    data[orc.hc_pos] += lam_f * orc.hc_val
    return data


@pytest.mark.parametrize("curvature, shoulders", [("none", None), ("image", None), ("image+contact", None),
                                                 ("none", 2000.0)])
def test_hessian_pattern_sums_equal_the_whole_window_sums(curvature, shoulders):
    """Summed at the pattern's entries only (the torque term by syrk, the image term
    and the curvature in q), in a reused buffer, the Hessian is the whole-window sum to
    rounding (twice: the buffer holds the previous call's); with the shoulders' torques
    weighed apart too (``shoulder_torque_factor``)."""
    orc, x = _oracle_at_start(shoulder_torque_factor=shoulders)
    assert (np.ptp(orc.u_w) > 0) == (shoulders is not None)
    orc.image_curvature = curvature != "none"
    orc.contact_curvature = curvature == "image+contact"
    lam_g = np.random.default_rng(2).normal(size=orc.ng)
    for lam_f in (1.0, 0.7):
        got = orc.hess(x, lam_f, lam_g)
        want = _whole_window_hessian(orc, x, lam_f, lam_g)
        assert np.allclose(got, want, rtol=1e-12, atol=1e-12 * np.abs(want).max())


def test_derivatives_alone_equal_grad_f_and_jac_g():
    """IPOPT's callbacks ask the derivatives alone; they are grad_f's and jac_g's."""
    orc, x = _oracle_at_start()
    f, grad = orc.grad_f(x)
    g, jd = orc.jac_g(x)
    assert np.array_equal(orc.gradient(x), grad) and np.array_equal(orc.jacobian(x), jd)
    assert f == orc.f(x) and np.array_equal(g, orc.g(x))
    # the contact rows kept with the evaluation are those of the points evaluated last
    orc.cache_key = None
    assert np.array_equal(orc.g(x), g)


def test_sparsity_patterns_equal_the_coo_construction():
    """One sort of the entries' keys gives the pattern and positions a COO-to-CSC
    conversion and a search give (the old construction)."""
    import scipy.sparse as sp
    from solvers.interpolation.oracle import Oracle
    rng = np.random.default_rng(5)
    shape = (40, 30)
    parts = [(rng.integers(0, shape[0], m), rng.integers(0, shape[1], m)) for m in (300, 0, 17)]
    S, pos = Oracle._pattern(shape, parts)
    rows = np.concatenate([r for r, _ in parts])
    cols = np.concatenate([c for _, c in parts])
    want = sp.csc_matrix((np.ones(len(rows)), (rows, cols)), shape=shape)
    want.sum_duplicates()
    want.sort_indices()
    assert S.shape == shape and S.has_sorted_indices
    assert np.array_equal(S.indptr, want.indptr) and np.array_equal(S.indices, want.indices)
    col_of = np.repeat(np.arange(shape[1]), np.diff(want.indptr))
    skey = col_of * shape[0] + want.indices
    for (r, c), p in zip(parts, pos):
        assert np.array_equal(p, np.searchsorted(skey, c * shape[0] + r))
    # and on a segment's program: every entry lands where its row and column are
    orc, _ = _oracle_at_start()
    for M in (orc.J_sp, orc.H_sp):
        col_of = np.repeat(np.arange(M.shape[1]), np.diff(M.indptr))
        assert np.all(np.diff(col_of * M.shape[0] + M.indices) > 0)       # sorted, no duplicates
    lay = orc.lay
    H_col = np.repeat(np.arange(orc.H_sp.shape[1]), np.diff(orc.H_sp.indptr))
    assert np.array_equal(orc.H_sp.indices[orc.h_pos], lay.win_x[orc.h_t, orc.h_a])
    assert np.array_equal(H_col[orc.h_pos], lay.win_x[orc.h_t, orc.h_b])


def test_mapped_functions_are_shared_per_frames_and_threads():
    fn = framemodel.frame_functions(()).values
    try:
        framemodel.set_map_threads(2)
        a = framemodel.mapped(fn, 6, range(1, 6))
        assert framemodel.mapped(fn, 6, range(1, 6)) is a
        assert framemodel.mapped(fn, 7, range(1, 6)) is not a
        assert framemodel.mapped(fn, 6, range(1, 6), threads=False) is not a
        framemodel.set_map_threads(1)
        assert framemodel.mapped(fn, 6, range(1, 6)) is framemodel.mapped(fn, 6, range(1, 6), threads=False)
    finally:
        framemodel.set_map_threads(None)
