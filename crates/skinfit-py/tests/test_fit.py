"""skinfit.fit / search / reconstruct on numpy arrays, against the CLI and exact LBS data."""

import inspect
import json
import logging
import os
import shutil
import subprocess
import threading
import time

import numpy as np
import pytest

import skinfit
from conftest import ROOT, SHARED, read_pc2, strip_lbs, write_obj, write_pc2


def test_defaults_are_the_cores():
    d = skinfit._skinfit.defaults()
    for fn in (skinfit.fit, skinfit.search):
        for name, p in inspect.signature(fn).parameters.items():
            if name in d and name != "max_influences" and p.default is not inspect.Parameter.empty:
                assert p.default == d[name], (fn.__name__, name)
    sig = inspect.signature(skinfit.fit).parameters
    missing = [k for k in d if k not in sig and k != "max_bones"]
    assert not missing, f"fit lacks options {missing}"
    assert d["max_influences"] == 4 and sig["max_influences"].default is None


def test_stages_are_logged(caplog):
    """The pruning start and its trades are named through `logging` at INFO (loggers
    skinfit_core.*), and nothing is at WARNING."""
    rest, frames, _, _, faces = strip_lbs()

    def stages(level):
        caplog.clear()
        with caplog.at_level(level, logger="skinfit_core"):
            skinfit.fit(rest, frames, bones=4, max_influences=2, seed=0, triangles=faces)
        return [r.getMessage() for r in caplog.records if r.name.startswith("skinfit_core.")]

    said = stages(logging.INFO)
    assert any(m.startswith("pruning start: 6 bones clustered") for m in said), said
    assert any(m.startswith("pruning: 6 → 5 bones") for m in said), said
    assert any(m.startswith("trade 1: squared error") for m in said), said
    assert stages(logging.WARNING) == []


def test_exact_lbs_is_recovered():
    rest, frames, w, T, faces = strip_lbs()
    f = skinfit.fit(rest, frames, bones=4, max_influences=2, seed=0, triangles=faces)
    n, p = len(rest), len(frames)
    assert f.weights.shape == (n, 2) and f.indices.shape == (n, 2)
    assert f.transforms.shape == (p, 4, 3, 4)
    # within 1e-5 of the diagonal (the frames are stored as float32)
    assert f.rms < 1e-5 * f.diag, f
    # the weights are the generator's, up to the order of the bones
    dense = np.zeros((n, 4))
    np.add.at(dense, (np.arange(n)[:, None], f.indices), f.weights)
    match = [int(np.argmax(dense[w[:, b] == 1.0].sum(axis=0))) for b in range(4)]
    assert sorted(match) == [0, 1, 2, 3]
    assert np.abs(dense[:, match] - w).max() < 1e-2
    assert np.abs(f.transforms[:, match] - T).max() < 1e-2
    # reconstruct is the model's positions and the error is theirs
    r = f.reconstruct(rest)
    assert r.shape == (p, n, 3) and r.dtype == np.float64
    rms = np.sqrt(np.mean((r - frames.astype(np.float32)) ** 2))
    assert rms == pytest.approx(f.rms, rel=1e-6)
    np.testing.assert_allclose(
        skinfit.reconstruct(rest, f.weights, f.indices, f.transforms_4x4()), r, atol=1e-12
    )
    h = f.transforms_4x4()
    assert h.shape == (p, 4, 4, 4) and np.all(h[..., 3, :] == [0, 0, 0, 1])
    np.testing.assert_allclose(f.weights.sum(axis=1), 1.0, atol=1e-12)


def horse_gallop(tmp_path, cli):
    """horse-gallop's .pc2/.obj from ../shared when present; otherwise the shipped sample
    samples/dembones-bone.glb baked by the CLI into a .pc2 (world-space frames), with an .obj
    of its frame 0 (one triangle: the faces do not enter a fit)."""
    pc2 = SHARED / "meshseq" / "horse-gallop.pc2"
    if pc2.exists():
        return pc2, SHARED / "meshseq" / "horse-gallop.obj", 20
    baked = tmp_path / "dembones-bone.pc2"
    subprocess.run([cli, "bake", str(ROOT / "samples" / "dembones-bone.glb"), str(baked)],
                   check=True, capture_output=True)
    write_obj(tmp_path / "dembones-bone.obj", read_pc2(baked)[0], [[0, 1, 2]])
    return baked, tmp_path / "dembones-bone.obj", 10


@pytest.fixture(scope="module")
def horse(tmp_path_factory):
    """horse-gallop compressed by the CLI, and fitted from Python on its numpy arrays with the
    same seed."""
    from conftest import skinfit_bin

    cli = skinfit_bin()
    if cli is None:
        pytest.skip("no skinfit binary (set SKINFIT_BIN or cargo build --release)")
    tmp = tmp_path_factory.mktemp("horse")
    pc2, obj, bones = horse_gallop(tmp, cli)
    frames = read_pc2(pc2)
    seed = 3
    subprocess.run(
        [cli, "compress", str(pc2), "--mesh", str(obj), str(tmp / "out.glb"),
         "-b", str(bones), "--seed", str(seed), "-j", "2", "-q",
         "--report", str(tmp / "r.json")],
        check=True,
    )
    report = json.loads((tmp / "r.json").read_text())
    report = report[0] if isinstance(report, list) else report
    f = skinfit.fit(frames[0], frames, bones=bones, seed=seed, threads=2)
    return dict(tmp=tmp, pc2=pc2, obj=obj, bones=bones, seed=seed, frames=frames,
                report=report, fit=f)


def test_fit_gives_the_error_of_skinfit_compress(horse):
    f, report = horse["fit"], horse["report"]
    want = report["groups"][0]["fit_error"]
    for key in ("erms", "disper", "max_avg_dist", "rms", "max", "erms_diag", "diag"):
        assert getattr(f, key) == pytest.approx(want[key], rel=1e-9), key
    assert f.bones == report["bones"]
    assert len(f.history) == len(report["groups"][0]["history"])


def test_compress_from_python_writes_the_clis_file(horse):
    tmp = horse["tmp"]
    got = skinfit.compress(horse["pc2"], tmp / "py.glb", mesh=horse["obj"],
                           bones=horse["bones"], seed=horse["seed"], threads=2)
    assert got["status"] == "ok" and got["error"] == horse["report"]["error"]
    assert (tmp / "py.glb").read_bytes() == (tmp / "out.glb").read_bytes()


def test_the_report_names_every_fit_option(tmp_path):
    """compress's report holds the fit options it ran with, by the names fit() takes them: the
    defaults but for what the call set."""
    r = skinfit.compress(ROOT / "samples" / "dembones-bone.glb", tmp_path / "o.glb",
                         bones=6, restarts=2, splits=1, seed=3)
    d = skinfit._skinfit.defaults()
    for extra in ("max_bones", "skeleton_iterations", "skeleton_lbfgs_iterations"):
        d.pop(extra)
    d.update(bones=6, restarts=2, splits=1, seed=3)
    assert r["options"] == d


def test_reconstruct_agrees_with_three_js_playing_the_clis_file(horse):
    play = ROOT / "tests" / "e2e" / "play.mjs"
    three = ROOT / "tests" / "e2e" / "node_modules" / "three"
    if shutil.which("node") is None or not three.exists():
        if os.environ.get("CI"):
            pytest.fail("three.js is not installed (cd tests/e2e && npm ci)")
        pytest.skip("three.js is not installed (cd tests/e2e && npm ci)")
    tmp, f, frames = horse["tmp"], horse["fit"], horse["frames"]
    subprocess.run(["node", str(play), str(tmp / "out.glb"), str(tmp / "three.pc2")],
                   check=True, capture_output=True)
    played = read_pc2(tmp / "three.pc2")
    ours = f.reconstruct(frames[0])
    assert played.shape == ours.shape
    worst = np.linalg.norm(ours - played, axis=2).max()
    assert worst <= 1e-5 * f.diag, f"{worst / f.diag:.2e} of the diagonal"


def test_progress_sees_every_iteration():
    rest, frames, *_ = strip_lbs()
    seen = []
    f = skinfit.fit(rest, frames, bones=4, progress=seen.append)
    assert seen == f.history and len(seen) > 2
    assert {"phase", "iteration", "sq_error", "erms", "objective", "decrease"} <= set(seen[0])
    assert f.stop in ("converged", "iteration cap", "no progress")


def test_an_exception_in_progress_stops_the_fit():
    rest, frames, *_ = strip_lbs()

    class Enough(Exception):
        pass

    def stop(record):
        if record["iteration"] >= 2:
            raise Enough

    with pytest.raises(Enough):
        skinfit.fit(rest, frames, bones=4, method="linear", progress=stop)


def long_fit_data():
    rng = np.random.default_rng(7)
    rest = rng.normal(size=(3000, 3))
    frames = rest[None] + rng.normal(scale=0.05, size=(40, 3000, 3))
    # a linear fit that never stops by itself
    options = dict(bones=16, method="linear", iterations=10**9, tolerance=1e-300,
                   patience=10**9)
    return rest, frames, options


def test_ctrl_c_stops_a_fit_within_a_second():
    import os
    import signal

    rest, frames, options = long_fit_data()
    sent = []

    def interrupt():
        time.sleep(1.5)
        sent.append(time.monotonic())
        os.kill(os.getpid(), signal.SIGINT)

    threading.Thread(target=interrupt, daemon=True).start()
    seen = []
    with pytest.raises(KeyboardInterrupt):
        skinfit.fit(rest, frames, progress=seen.append, **options)
    late = time.monotonic() - sent[0]
    assert late < 1.0, f"stopped {late:.2f} s after the interrupt"
    assert len(seen) > 1  # it was iterating


def test_two_threads_fit_at_once():
    rest, frames, *_ = strip_lbs()
    alone = [skinfit.fit(rest, frames, bones=4, seed=s).rms for s in (0, 1)]
    results = {}

    def run(s):
        results[s] = skinfit.fit(rest, frames, bones=4, seed=s, threads=1).rms

    threads = [threading.Thread(target=run, args=(s,)) for s in (0, 1)]
    for t in threads:
        t.start()
    for t in threads:
        t.join(timeout=120)
    assert results == {0: alone[0], 1: alone[1]}


def test_the_gil_is_released_during_a_fit():
    rest, frames, options = long_fit_data()
    ticks = []
    stop = threading.Event()

    def count():
        while not stop.is_set():
            ticks.append(1)
            time.sleep(0.001)

    def enough(record):
        if record["iteration"] >= 30:
            raise StopIteration

    t = threading.Thread(target=count)
    t.start()
    try:
        with pytest.raises(StopIteration):
            skinfit.fit(rest, frames, progress=enough, **options)
    finally:
        stop.set()
        t.join()
    assert len(ticks) > 20


def test_search_meets_a_budget():
    rest, frames, *_ = strip_lbs()
    f = skinfit.search(rest, frames, max_error="0.1%", max_influences=2)
    assert f.met is True and f.rms <= 1e-3 * f.diag
    assert 1 <= f.bones <= 6 and f.curve and "bones" in f.curve[0]
    g = skinfit.search(rest, frames, max_error=1e-12, max_bones=2, max_influences=2)
    assert g.met is False and g.bones <= 2


def test_skeleton_gives_parents_and_joints():
    rest, frames, _, _, faces = strip_lbs()
    f = skinfit.fit(rest, frames, bones=4, max_influences=2, skeleton=True,
                    skeleton_iterations=20, triangles=faces)
    assert f.parents.shape == (4,) and f.joints.shape == (4, 3)
    assert list(f.parents).count(-1) == 1
    assert any(p == "skeleton" for p, _ in f.stops)
    # L-BFGS on the rig runs by default, and not with skeleton_lbfgs_iterations=0
    assert any(p == "skeleton-lbfgs" for p, _ in f.stops)
    g = skinfit.fit(rest, frames, bones=4, max_influences=2, skeleton=True,
                    skeleton_iterations=20, skeleton_lbfgs_iterations=0, triangles=faces)
    assert not any(p == "skeleton-lbfgs" for p, _ in g.stops)
    plain = skinfit.fit(rest, frames, bones=4)
    assert plain.parents is None and plain.joints is None


def test_float32_noncontiguous_and_lists_are_taken():
    rest, frames, *_ = strip_lbs(n_per_bone=30, bones=2, frames=6)
    a = skinfit.fit(rest, frames, bones=2)
    b = skinfit.fit(rest.astype(np.float32).astype(np.float64).tolist(),
                    np.asfortranarray(frames.astype(np.float32)), bones=2)
    assert b.weights.shape == a.weights.shape
    # exact data: both fits end at the float32 floor (rms ≪ 1e-6 of the strip's length),
    # where the rounded rest pose may take the fit down another path to a different last bit
    np.testing.assert_allclose(b.rms, a.rms, rtol=1e-3, atol=1e-6)


def test_a_stopped_compress_leaves_no_file(tmp_path):
    rest, frames, options = long_fit_data()
    frames[0] = rest
    write_pc2(tmp_path / "noise.pc2", frames)
    write_obj(tmp_path / "noise.obj", rest, [[0, 1, 2]])
    seen = []

    def stop(record):
        seen.append(record)
        if len(seen) >= 5:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        skinfit.compress(tmp_path / "noise.pc2", tmp_path / "out.glb",
                         mesh=tmp_path / "noise.obj", progress=stop, **options)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["noise.obj", "noise.pc2"]


@pytest.mark.parametrize(
    "call, options, phase",
    [
        (skinfit.fit, dict(method="lbfgs"), "lbfgs"),
        (skinfit.fit, dict(method="both"), "lbfgs"),
        (skinfit.fit, dict(method="linear"), "linear"),
        (skinfit.fit, dict(skeleton=True), "skeleton"),
        (skinfit.search, dict(max_error=1e-9, max_bones=8), "reduced"),
    ],
)
def test_every_solver_phase_can_be_stopped(call, options, phase):
    rest, frames, *_ = strip_lbs()
    frames = frames + np.random.default_rng(3).normal(scale=1e-3, size=frames.shape)

    class Stop(Exception):
        pass

    seen = []

    def progress(record):
        seen.append(record["phase"])
        if record["phase"] == phase and record["iteration"] >= 2:
            raise Stop

    with pytest.raises(Stop):
        call(rest, frames, bones=4, progress=progress, **options)
    # and the next call runs as usual
    assert skinfit.fit(rest, frames, bones=4).bones == 4
