"""The sampling plan: a pure function of the call and its keys' statistics, checked against
the rules the documentation states (warpquat.plan, Sampler's docstring)."""

import numpy as np
import pytest

import warpquat as wq
from warpquat import reference as R
from warpquat.plan import ARC_DENSITY, CPU_BLOCK, CUDA_BEZIER_BLOCK, CUDA_BLOCK, CUDA_SLERP_ARC_DENSITY, plan_sampling

from .conftest import random_unit_quats


@pytest.mark.parametrize("cuda", [False, True])
def test_slerp_form_follows_density_and_precision(cuda):
    # the arc tables from ARC_DENSITY frames a key, on CUDA from CUDA_SLERP_ARC_DENSITY (its
    # polynomial kernel is as fast up to there, with no tables to build)
    keys = 3000
    density = CUDA_SLERP_ARC_DENSITY if cuda else ARC_DENSITY
    assert density > 10 if cuda else density < 10
    for frames, form in ((600, "polynomial"), (density * keys - 1, "polynomial"), (density * keys, "arc")):
        assert plan_sampling("slerp", float32=True, cuda=cuda, frames=frames, keys=keys).form == form
    assert plan_sampling("slerp", float32=False, cuda=cuda, frames=10**6, keys=keys).form == "trigonometric"
    assert plan_sampling("slerp", float32=True, cuda=cuda, frames=10, keys=keys, slerp_form="arc").form == "arc"
    for method in ("held", "lerp", "nlerp"):
        plan = plan_sampling(method, float32=True, cuda=cuda, frames=10**6, keys=keys)
        assert plan.form == "none" and plan.bezier == "none" and not plan.uses_arc_tables


def test_the_polynomial_slerp_takes_four_terms_where_they_suffice_on_the_cpu(rng):
    """slerp's polynomial form evaluates "near" on the CPU (four series terms where the ends
    lie within 14 degrees, eight elsewhere) and "full" on CUDA (where a warp taking both
    branches pays for both); the two agree with the float64 reference alike, on keys near
    and far apart, across the 14-degree switch."""
    from warpquat import reference as R
    from warpquat.plan import check_runnable

    assert plan_sampling("slerp", float32=True, cuda=False, frames=10, keys=10).inner == "near"
    assert plan_sampling("slerp", float32=True, cuda=True, frames=10, keys=10).inner == "full"
    assert plan_sampling("slerp", float32=True, cuda=False, frames=10**4, keys=10).inner == "none"  # arc
    base = random_unit_quats(rng, (1, 600), np.float64)
    steps = rng.normal(size=(1, 600, 4)) * np.linspace(0.01, 1.2, 600)[None, :, None]  # 1 to 90+ degrees
    keys = np.concatenate([base, R.normalize(base + steps)]).astype(np.float32)
    times = np.linspace(0.0, 1.0, 41)
    sampler = wq.Sampler(keys, np.array([0.0, 1.0]), method="slerp", device="cpu", slerp_form="polynomial")
    near = sampler.plan(times.size)
    full = near._replace(inner="full")
    with pytest.raises(ValueError, match="'near' or 'full'"):
        check_runnable(near._replace(inner="none"), method="slerp", float32=True)
    want = R.sample(keys.astype(np.float64), np.array([0.0, 1.0]), times, method="slerp")
    for plan in (near, full):
        got = sampler.sample_device(wp_times(times), plan=plan).numpy().reshape(want.shape)
        assert R.rotation_angle(got, want).max() < 4e-7


def wp_times(times):
    import warp as wp

    return wp.array(times, dtype=wp.float64, device="cpu")


def test_a_one_shot_checks_its_keys_where_they_are_read_only_where_its_kernel_reads_keys_alone():
    """key_check "where_read" (the kernel makes each key unit where it reads it) for keys as
    given, on the CPU, under ARC_DENSITY frames a key, where the kernel reads two keys alone
    (held, lerp, nlerp, slerp's polynomial and sine forms); the arc tables, the Bezier,
    denser calls, CUDA and keys already prepared take "before"."""
    from warpquat.plan import check_runnable

    sparse = dict(cuda=False, frames=600, keys=3000, keys_as_given=True)
    assert plan_sampling("slerp", float32=True, **sparse).key_check == "where_read"
    assert plan_sampling("slerp", float32=False, **sparse).key_check == "where_read"  # the sine form
    assert "keys checked where read" in str(plan_sampling("slerp", float32=True, **sparse))
    assert plan_sampling("slerp", float32=True, **(sparse | {"frames": ARC_DENSITY * 3000})).key_check == "before"
    assert plan_sampling("slerp", float32=False, **(sparse | {"cuda": True})).key_check == "before"
    assert plan_sampling("held", float32=True, **(sparse | {"cuda": True})).key_check == "before"
    assert plan_sampling("slerp", float32=True, block=(8, 1), **sparse).key_check == "before"  # segment loop
    assert plan_sampling("slerp", float32=True, **(sparse | {"keys_as_given": False})).key_check == "before"
    for method in ("held", "lerp", "nlerp"):
        assert plan_sampling(method, float32=True, **sparse).key_check == "where_read"
        assert plan_sampling(method, float32=True, **(sparse | {"frames": ARC_DENSITY * 3000})).key_check == "before"
    assert plan_sampling("bezier", float32=True, **sparse).key_check == "before"
    arc = plan_sampling("slerp", float32=True, cuda=False, frames=10**5, keys=10)
    with pytest.raises(ValueError, match="checked where read by the kernels that read two keys alone"):
        check_runnable(arc._replace(key_check="where_read"), method="slerp", float32=True)


@pytest.mark.parametrize("frames", [600, 30_000, 10**6])
def test_a_cuda_one_shot_slerp_checks_its_keys_where_read_in_the_polynomial_form_at_any_density(frames):
    """CUDA_ONE_SHOT_WHERE_READ: a float32 slerp over keys as given on CUDA ("auto") takes
    the polynomial form (eight terms), its keys checked where the segment loop reads them,
    sparse or dense: no key pass, no arc tables; a sampler's own keys, another form asked
    for, float64 and a frame loop's block keep the rule of the density."""
    from warpquat.plan import CUDA_ONE_SHOT_WHERE_READ, check_runnable

    assert CUDA_ONE_SHOT_WHERE_READ
    one_shot = dict(cuda=True, frames=frames, keys=3000, keys_as_given=True, single_use=True, joints=200)
    plan = plan_sampling("slerp", float32=True, **one_shot)
    assert (plan.form, plan.inner, plan.loop, plan.key_check) == ("polynomial", "full", "segments", "where_read")
    check_runnable(plan, method="slerp", float32=True)
    dense = frames >= CUDA_SLERP_ARC_DENSITY * 3000
    for other in (dict(keys_as_given=False), dict(slerp_form="arc"), dict(block=(1, 256))):
        kept = plan_sampling("slerp", float32=True, **(one_shot | other))
        assert kept.key_check == "before" and kept.form == ("arc" if dense or "slerp_form" in other else "polynomial")
    assert plan_sampling("slerp", float32=False, **one_shot).key_check == "before"
    with pytest.raises(ValueError, match="checked where read"):
        check_runnable(plan._replace(inner="near"), method="slerp", float32=True)


def test_a_small_one_shot_checks_its_keys_where_read_at_any_density():
    """A one-shot call of under SMALL_ONE_SHOT samples (frames x joints) over keys as given
    on the CPU checks them where its kernel reads them, and float32's "auto" takes the
    polynomial form, at any density: the key pass and the arc tables cost more in launches
    and arrays than they save there. A larger call, a sampler's own keys, CUDA and the
    Bezier keep the density's rule."""
    from warpquat.plan import SMALL_ONE_SHOT

    frames, keys = 40 * ARC_DENSITY, 40  # dense: the arc tables by the density alone
    joints = SMALL_ONE_SHOT // frames - 1
    small = dict(cuda=False, frames=frames, keys=keys, joints=joints, keys_as_given=True)
    plan = plan_sampling("slerp", float32=True, **small)
    assert (plan.key_check, plan.form) == ("where_read", "polynomial")
    assert plan_sampling("slerp", float32=False, **small).key_check == "where_read"  # the sine form
    for method in ("held", "lerp", "nlerp"):
        assert plan_sampling(method, float32=True, **small).key_check == "where_read"
    large = plan_sampling("slerp", float32=True, **(small | {"joints": joints + 2}))
    assert (large.key_check, large.form) == ("before", "arc")
    assert plan_sampling("slerp", float32=True, **(small | {"joints": None})).form == "arc"
    prepared = plan_sampling("slerp", float32=True, single_use=True, **(small | {"keys_as_given": False}))
    assert (prepared.key_check, prepared.form) == ("before", "polynomial")  # keys checked before: no tables
    sampler = plan_sampling("slerp", float32=True, **(small | {"keys_as_given": False}))
    assert (sampler.key_check, sampler.form) == ("before", "arc")  # a sampler for calls to come
    on_cuda = dict(small, cuda=True, keys_as_given=False)
    assert plan_sampling("slerp", float32=True, **on_cuda).form == "polynomial"  # CUDA's density rule
    assert plan_sampling("slerp", float32=True, **(on_cuda | {"frames": CUDA_SLERP_ARC_DENSITY * keys})).form == "arc"
    assert plan_sampling("slerp", float32=True, slerp_form="arc", **small).key_check == "before"
    bezier = plan_sampling("bezier", float32=True, **small)
    assert (bezier.key_check, bezier.form) == ("before", "arc")


def test_blocks_loops_and_threads():
    cpu = plan_sampling("slerp", float32=True, cuda=False, frames=100, keys=10, threads=8)
    assert cpu.block == CPU_BLOCK and cpu.loop == "frames" and cpu.threads == 8
    gpu = plan_sampling("slerp", float32=True, cuda=True, frames=100, keys=10, threads=8)
    assert gpu.block == CUDA_BLOCK and gpu.loop == "segments" and gpu.threads == 1
    assert plan_sampling("bezier", float32=True, cuda=True, frames=100, keys=10).block == CUDA_BEZIER_BLOCK
    assert plan_sampling("held", float32=True, cuda=False, frames=100, keys=10, block=(16, 1)).loop == "segments"


def test_bezier_inner_levels_and_the_fitted_curve():
    dense = dict(float32=True, frames=1000, keys=10)
    assert plan_sampling("bezier", cuda=False, longest_leg=0.1, **dense).inner == "short"
    assert plan_sampling("bezier", cuda=False, longest_leg=0.5, **dense).inner == "near"
    assert plan_sampling("bezier", cuda=True, longest_leg=0.5, **dense).inner == "near"  # CUDA_ARC_BEZIER_INNER
    # the de Casteljau kernel, no arc tables: its SLERPs four series terms where they suffice
    # on the CPU, eight everywhere on CUDA
    sparse = plan_sampling("bezier", cuda=False, float32=True, frames=10, keys=10, longest_leg=0.1)
    assert sparse.form == "polynomial" and sparse.inner == "near" and not sparse.uses_arc_tables
    assert plan_sampling("bezier", cuda=True, float32=True, frames=10, keys=10).inner == "full"
    assert "near SLERPs" in str(sparse)
    assert plan_sampling("bezier", cuda=False, float32=False, frames=10, keys=10).inner == "none"  # sine form
    fitted = plan_sampling("bezier", cuda=True, fitted=True, longest_leg=0.1, **dense)
    assert fitted.bezier == "fitted" and fitted.inner == "none" and fitted.uses_arc_tables
    assert "fitted curve" in str(fitted) and "segments loop" in str(fitted)


def test_a_samplers_plan_is_what_it_runs(rng):
    """Sampler.plan gives the statistics-dependent parts (the fit's decision); the kernel
    it names is the one sampling runs: the plan's form gives the same bits as asking for it."""
    keys = random_unit_quats(rng, (20, 8), np.float32)
    key_times = np.arange(20.0)
    sparse, dense = np.linspace(0, 19, 30), np.linspace(0, 19, 20 * ARC_DENSITY)
    sampler = wq.Sampler(keys, key_times, method="slerp", device="cpu")
    assert sampler.plan(sparse.size).form == "polynomial" and sampler.plan(dense.size).form == "arc"
    for times in (sparse, dense):
        form = sampler.plan(times.size).form
        asked = wq.Sampler(keys, key_times, method="slerp", device="cpu", slerp_form=form)
        assert np.array_equal(sampler(times), asked(times))
    smooth = np.cumsum(rng.normal(size=(20, 8, 4)) * 0.02, axis=0) + np.array([0.1, 0.2, -0.3, 1.0])
    smooth = (smooth / np.linalg.norm(smooth, axis=-1, keepdims=True)).astype(np.float32)
    bezier = wq.Sampler(smooth, key_times, method="bezier", device="cpu")
    assert bezier.plan(20 * wq.fitting.FIT_DENSITY).bezier == "fitted"
    assert bezier.plan(20 * 2).bezier == "exact"


def test_a_single_use_bezier_makes_its_handles_where_it_samples_only_when_sparse():
    from warpquat.plan import WINDOW_DENSITY, check_runnable

    sparse = dict(float32=True, keys=1000, frames=int(WINDOW_DENSITY * 1000) - 1)
    assert plan_sampling("bezier", cuda=False, window_handles=True, **sparse).handles == "window"
    assert "handles where it samples" in str(plan_sampling("bezier", cuda=False, window_handles=True, **sparse))
    assert plan_sampling("bezier", cuda=False, **sparse).handles == "tables"  # a sampler for calls to come
    assert plan_sampling("bezier", cuda=True, window_handles=True, **sparse).handles == "tables"  # full SLERPs
    assert plan_sampling("bezier", cuda=False, window_handles=True, float32=True, keys=1000,
                         frames=int(WINDOW_DENSITY * 1000) + 1).handles == "tables"
    assert plan_sampling("slerp", cuda=False, window_handles=True, **sparse).handles == "none"
    dense = plan_sampling("bezier", cuda=False, float32=True, keys=10, frames=1000)
    with pytest.raises(ValueError, match="handles 'window' runs the polynomial Bezier"):
        check_runnable(dense._replace(handles="window"), method="bezier", float32=True)
    with pytest.raises(ValueError, match="does not go with method"):
        check_runnable(dense._replace(handles="none"), method="bezier", float32=True)


def test_a_one_call_exact_arc_bezier_on_cuda_makes_its_control_points_once_a_segment(monkeypatch):
    """CUDA's one-call exact Bezier in the arc form (from ARC_DENSITY frames a key) makes
    its control points and first-level arcs from each segment's window in the segment loop
    (CUDA_ONE_SHOT_WINDOW): no table, and over keys as given each key checked where read; a
    sampler for calls to come, the fit, the polynomial form (under ARC_DENSITY, its SLERPs
    "full"), a block of several joints and a plan that read the longest leg (which built
    the tables) keep the tables, as does the CPU (its one-call curve the vectorised window)."""
    from warpquat import plan as wq_plan
    from warpquat.plan import ARC_DENSITY, check_runnable

    call = dict(float32=True, cuda=True, keys=1000, frames=10 * 1000, joints=1024)
    plan = plan_sampling("bezier", window_handles=True, **call)
    assert (plan.form, plan.inner, plan.loop, plan.handles) == ("arc", "near", "segments", "window"), plan
    assert plan.block == wq_plan.CUDA_BEZIER_WINDOW_BLOCK
    assert plan_sampling("bezier", window_handles=True, block=(8, 1), **call).block == (8, 1)  # as asked
    assert not plan.uses_arc_tables and "handles where it samples" in str(plan) and plan.key_check == "before"
    check_runnable(plan, method="bezier", float32=True, cuda=True)
    as_given = plan_sampling("bezier", window_handles=True, keys_as_given=True, single_use=True, **call)
    assert as_given == plan._replace(key_check="where_read"), as_given  # it reads four keys and no table
    check_runnable(as_given, method="bezier", float32=True, cuda=True)
    assert plan_sampling("bezier", **call).handles == "tables"  # a sampler for calls to come
    assert plan_sampling("bezier", window_handles=True, fitted=True, **call).handles == "tables"
    assert plan_sampling("bezier", window_handles=True, **{**call, "frames": ARC_DENSITY * 1000 - 1}
                         ).handles == "tables"
    assert plan_sampling("bezier", window_handles=True, block=(1, 4), **call).handles == "tables"
    assert plan_sampling("bezier", window_handles=True, longest_leg=1.0, **call).handles == "tables"  # tables built
    assert plan_sampling("bezier", window_handles=True, **{**call, "cuda": False, "wide_steps": 1.0}
                         ).handles == "tables"
    with pytest.raises(ValueError, match="arc Bezier with near inner levels in the segment loop"):
        check_runnable(plan._replace(inner="full"), method="bezier", float32=True, cuda=True)
    with pytest.raises(ValueError, match="arc Bezier with near inner levels in the segment loop"):
        check_runnable(plan._replace(loop="frames", block=(1, 256)), method="bezier", float32=True)
    monkeypatch.setattr(wq_plan, "CUDA_ONE_SHOT_WINDOW", False)
    assert plan_sampling("bezier", window_handles=True, **call).handles == "tables"


def test_the_cpu_bezier_takes_the_vectorised_loop_and_a_one_call_one_its_window():
    """The gathered loop (warpquat._gathered): an exact float32 Bezier on the CPU of
    GATHERED_MIN_SAMPLES samples or more, in the polynomial form with near SLERPs at any
    density (over the arc tables "auto" would take from ARC_DENSITY), its handles made where
    it samples for a one-call Bezier under GATHERED_WINDOW_DENSITY frames a key, from its
    tables otherwise; never on CUDA, for the fit, for the sine or arc form asked, for one
    joint a thread, below its size, or over keys whose wide steps are not known or too many."""
    from warpquat.plan import (
        ARC_DENSITY,
        GATHERED_MAX_WIDE_STEPS,
        GATHERED_MIN_SAMPLES,
        GATHERED_WINDOW_DENSITY,
        check_runnable,
        gathered_handles,
    )

    joints = 200
    frames = GATHERED_MIN_SAMPLES // joints + 1
    for keys in (frames * 3, frames // (ARC_DENSITY + 1)):  # under a frame a key, and where "auto" takes arcs
        call = dict(float32=True, frames=frames, keys=keys, joints=joints, wide_steps=GATHERED_MAX_WIDE_STEPS)
        for window_handles, handles in ((True, "window"), (False, "tables")):
            plan = plan_sampling("bezier", cuda=False, window_handles=window_handles, **call)
            assert (plan.loop, plan.handles, plan.form, plan.inner) == ("gathered", handles, "polynomial", "near"), plan
            assert gathered_handles("bezier", cuda=False, window_handles=window_handles, **call) == handles
            assert "gathered loop" in str(plan)
        assert plan_sampling("bezier", cuda=True, window_handles=True, **call).loop == "segments"
        assert plan_sampling("bezier", cuda=False, fitted=True, **call).loop == "frames"
        for form in ("trigonometric", "arc"):
            assert plan_sampling("bezier", cuda=False, slerp_form=form, **call).loop == "frames"
        assert plan_sampling("bezier", cuda=False, block=(8, 1), **call).loop == "segments"
        assert plan_sampling("bezier", cuda=False, **{**call, "joints": joints // 2}).loop == "frames"
        assert plan_sampling("slerp", cuda=False, **call).loop == "frames"
        for wide_steps in (None, 2 * GATHERED_MAX_WIDE_STEPS):  # not known, or too many wide steps
            assert plan_sampling("bezier", cuda=False, window_handles=True, **{**call, "wide_steps": wide_steps}
                                 ).loop == "frames"
    dense = dict(float32=True, keys=100, frames=GATHERED_WINDOW_DENSITY * 100, joints=joints, window_handles=True,
                 wide_steps=0.0)
    assert plan_sampling("bezier", cuda=False, **dense).handles == "tables"
    assert plan_sampling("bezier", cuda=False, **{**dense, "frames": dense["frames"] - 1}).handles == "window"
    arcs = plan_sampling("bezier", cuda=False, slerp_form="arc", **dense)
    with pytest.raises(ValueError, match="gathered loop runs the exact polynomial Bezier with near SLERPs"):
        check_runnable(arcs._replace(loop="gathered"), method="bezier", float32=True)
    gathered = plan_sampling("bezier", cuda=False, **dense)
    check_runnable(gathered, method="bezier", float32=True)
    with pytest.raises(ValueError, match="gathered loop runs on the CPU"):  # a CUDA sampler given the CPU's plan
        check_runnable(gathered, method="bezier", float32=True, cuda=True)


def test_a_sampler_measures_its_keys_steps_for_the_vectorised_loop(rng):
    """Keys of which many consecutive pairs lie farther apart than a four-term SLERP reaches
    (the vectorised Bezier would evaluate those samples again in scalar code) keep the
    frame loop; smooth keys take the gathered loop; the share is measured once a sampler
    and agrees with NumPy's."""
    from warpquat import _gathered
    from warpquat.plan import GATHERED_MAX_WIDE_STEPS

    key_times = np.arange(400.0)
    times = np.linspace(0, 399, 4000)
    smooth = R.normalize(np.cumsum(rng.normal(size=(400, 50, 4)) * 0.01, axis=0) + [0.1, 0.2, 0.3, 1.0])
    wild = R.normalize(rng.normal(size=(400, 50, 4)))
    for keys, loop in ((smooth, "gathered"), (wild, "frames")):
        sampler = wq.Sampler(keys.astype(np.float32), key_times, method="bezier", device="cpu",
                             bezier_evaluation="exact")
        assert sampler.plan(times.size).loop == loop
        dots = np.abs(np.sum(keys[1:] * keys[:-1], axis=-1))
        assert sampler._wide_steps == pytest.approx(np.mean(dots - 1 <= -0.03), abs=1e-3)
        assert (sampler._wide_steps <= GATHERED_MAX_WIDE_STEPS) == (loop == "gathered")
        assert _gathered.wide_step_share(sampler._keys[:1]) == 0.0
        half = sampler._keys[:, ::2]  # a view with gaps: measured on a copy
        assert _gathered.wide_step_share(half) == pytest.approx(np.mean(dots[:, ::2] - 1 <= -0.03), abs=1e-3)
