"""skinfit.dask: compress over assets on a 2-worker LocalCluster, failures per asset."""

import subprocess

import pytest

from conftest import strip_lbs, write_obj

distributed = pytest.importorskip("distributed")

import skinfit.dask  # noqa: E402


def obj_frames(folder, seed):
    rest, frames, _, _, faces = strip_lbs(n_per_bone=60, bones=3, frames=8, seed=seed)
    folder.mkdir()
    for p, f in enumerate(frames):
        write_obj(folder / f"frame{p:03d}.obj", f, faces)
    return folder


def test_compress_many_on_a_local_cluster(tmp_path, cli):
    assets = [obj_frames(tmp_path / f"asset{i}", seed=10 + i) for i in range(5)]
    bad = tmp_path / "broken.glb"
    bad.write_bytes(b"glTF\x02\x00\x00\x00not a glTF file at all")
    assets.insert(3, bad)
    out = tmp_path / "out"
    out.mkdir()
    options = dict(bones=3, seed=0, threads=1)
    with distributed.LocalCluster(
        n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None
    ) as cluster, distributed.Client(cluster) as client:
        assert len(client.scheduler_info()["workers"]) == 2
        reports = skinfit.dask.compress_many(client, [str(a) for a in assets], out_dir=str(out),
                                             **options)
    assert len(reports) == 6
    failed = [r for r in reports if r["status"] != "ok"]
    assert len(failed) == 1 and reports[3] is failed[0]
    assert failed[0]["input"] == str(bad) and failed[0]["error"] == "ValueError"
    assert str(bad) in failed[0]["message"]
    assert not (out / "broken.glb").exists()
    # every other file is the command line's, byte for byte
    for asset, report in zip(assets, reports):
        if asset == bad:
            continue
        assert report["status"] == "ok" and report["bones"] == 3, report
        ref = tmp_path / f"{asset.name}.cli.glb"
        subprocess.run([cli, "compress", str(asset), str(ref), "-b", "3", "--seed", "0",
                        "-j", "1", "-q"], check=True)
        got = out / f"{asset.name}.glb"
        assert report["output"] == str(got)
        assert got.read_bytes() == ref.read_bytes(), asset.name
