"""Bad input raises ValueError / OSError with one line saying what is wrong, never a crash."""

import numpy as np
import pytest

import skinfit
from conftest import strip_lbs


@pytest.fixture(scope="module")
def anim():
    rest, frames, *_ = strip_lbs(n_per_bone=30, bones=2, frames=6)
    return rest, frames


@pytest.mark.parametrize(
    "make, message",
    [
        (lambda r, f: (r[:, :2], f), "rest must be an (N, 3) array, got shape"),
        (lambda r, f: (r, f[:, :-1]), "frames must be a (P, N, 3) array with N ="),
        (lambda r, f: (r, f[0]), "frames must be a (P, N, 3) array"),
        (lambda r, f: (r[:0], f[:, :0]), "the mesh has no vertices"),
        (lambda r, f: (r, f[:0]), "do not make whole frames"),
        (lambda r, f: (r, np.where(np.arange(f.size).reshape(f.shape) == 40, np.nan, f)),
         "position of vertex 13 in frame 0 is not finite"),
        (lambda r, f: (np.where(np.arange(r.size).reshape(r.shape) == 4, np.inf, r), f),
         "rest position of vertex 1 is not finite"),
        (lambda r, f: ([["a", "b", "c"]], f), "rest is not an array of numbers"),
    ],
)
def test_bad_arrays(anim, make, message):
    rest, frames = make(*anim)
    with pytest.raises(ValueError) as e:
        skinfit.fit(rest, frames, bones=2)
    assert message in str(e.value) and "\n" not in str(e.value)


@pytest.mark.parametrize(
    "options, message",
    [
        (dict(bones=0), "invalid option bones: must be at least 1"),
        (dict(bones=10**6), "invalid option bones: 1000000 bones for"),
        (dict(bones=2, max_influences=9), "invalid option max_influences: 9 is not in 1..=8"),
        (dict(bones=2, max_influences=3), "invalid option max_influences: 3 influences but only 2 bones"),
        (dict(bones=-1), "invalid option bones: expected a whole number"),
        (dict(bones=2, method="fast"), "invalid option method: 'fast' is not one of"),
        (dict(bones=2, tolerance=-1.0), "invalid option tolerance"),
        (dict(bones=2, tolerance=float("nan")), "invalid option tolerance"),
        (dict(bones=2, trades=17), "invalid option trades: 17 is not in 0..=16"),
        (dict(bones=2, splits=17), "invalid option splits: 17 is not in 0..=16"),
        (dict(bones=2, restarts=0), "invalid option restarts: 0 is not in 1..=32"),
        (dict(bones=2, trade_gain=2.0), "invalid option trade_gain: 2 must be a number from 0 to 1"),
        (dict(bones=2, init="given-bones"), "needs a skinned input"),
        (dict(bones=2, threads=0), "threads must be at least 1"),
    ],
)
def test_bad_options(anim, options, message):
    with pytest.raises(ValueError) as e:
        skinfit.fit(*anim, **options)
    assert message in str(e.value) and "\n" not in str(e.value)


def test_unknown_option_is_a_type_error(anim):
    with pytest.raises(TypeError):
        skinfit.fit(*anim, bonez=2)
    with pytest.raises(TypeError, match="unexpected keyword argument 'colour'"):
        skinfit.search(*anim, max_error=0.1, colour="red")


def test_search_needs_a_target(anim):
    with pytest.raises(ValueError, match="a search needs max_error or max_distance"):
        skinfit.search(*anim)
    with pytest.raises(ValueError, match="unknown unit"):
        skinfit.search(*anim, max_error="3 parsecs")


def test_reconstruct_checks_its_model(anim):
    rest, frames = anim
    f = skinfit.fit(rest, frames, bones=2)
    with pytest.raises(ValueError, match="is not a bone"):
        skinfit.reconstruct(rest, f.weights, f.indices + 5, f.transforms)
    with pytest.raises(ValueError, match="weights must be an"):
        skinfit.reconstruct(rest, f.weights[1:], f.indices, f.transforms)
    with pytest.raises(ValueError, match="transforms must be"):
        skinfit.reconstruct(rest, f.weights, f.indices, f.transforms[..., :3])


def test_files_that_cannot_be_read_are_os_errors(tmp_path):
    missing = tmp_path / "nope.glb"
    with pytest.raises(OSError) as e:
        skinfit.compress(missing, tmp_path / "out.glb")
    assert str(missing) in str(e.value) and "\n" not in str(e.value)
    assert isinstance(e.value, FileNotFoundError)
    with pytest.raises(OSError):
        skinfit.inspect(missing)


def test_malformed_files_are_value_errors(tmp_path):
    bad = tmp_path / "bad.glb"
    bad.write_bytes(b"glTF\x02\x00\x00\x00garbage")
    with pytest.raises(ValueError) as e:
        skinfit.compress(bad, tmp_path / "out.glb")
    assert str(e.value).startswith(str(bad)) and "\n" not in str(e.value)
    assert not (tmp_path / "out.glb").exists()


def test_an_existing_output_needs_force(tmp_path):
    from conftest import write_obj, write_pc2

    rest, frames, _, _, faces = strip_lbs(n_per_bone=30, bones=2, frames=6)
    frames[0] = rest
    write_pc2(tmp_path / "a.pc2", frames)
    write_obj(tmp_path / "a.obj", rest, faces)
    out = tmp_path / "a.glb"
    out.write_bytes(b"keep")
    with pytest.raises(ValueError, match="exists"):
        skinfit.compress(tmp_path / "a.pc2", out, mesh=tmp_path / "a.obj", bones=2)
    assert out.read_bytes() == b"keep"
    r = skinfit.compress(tmp_path / "a.pc2", out, mesh=tmp_path / "a.obj", bones=2, force=True)
    assert r["status"] == "ok" and r["bones"] == 2 and out.read_bytes()[:4] == b"glTF"
    text = skinfit.inspect(tmp_path / "a.pc2", mesh=tmp_path / "a.obj")
    assert "point cache" in text
