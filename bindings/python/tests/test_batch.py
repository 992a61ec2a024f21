"""layermesh.batch.run: three scans and a corrupt one on a Dask LocalCluster with 2 worker
processes, and in the local process pool, against serial layermesh.pipeline runs: the same
reports (but for wall times) and byte-identical files; the corrupt scan is a failure record
with the library's message, and on Dask a task whose worker dies is a KilledWorker record;
neither loses anything else."""
import json
import logging
import os

import pytest

import layermesh as lm
import layermesh.batch
from conftest import data_dir

OPTS = dict(faces=700, level=1, metro_samples=20_000, fold_samples=10_000, picture_size=64, map_size=256)


@pytest.fixture(scope="module")
def scans(small_path, tmp_path_factory):
    """Two real scans (the horse cut to 8,000 triangles, Cesium Man), a generated sphere with
    the cut horse's file stem (so its directory is small8000-2) and a corrupt PLY."""
    import trimesh

    d = tmp_path_factory.mktemp("scans")
    sphere = d / "small8000.obj"
    trimesh.creation.icosphere(subdivisions=4).export(sphere)
    broken = d / "broken.ply"
    broken.write_text("ply\nformat ascii 1.0\nelement vertex 3\nend_header\n1 2\n")
    return [str(small_path), str(data_dir() / "CesiumMan.glb"), str(sphere), str(broken)]


def without_times(report):
    """report.json without its wall times: the top-level and per-stage "seconds"."""
    r = {k: v for k, v in report.items() if k != "seconds"}
    r["stages"] = [{k: v for k, v in s.items() if k != "seconds"} for s in report["stages"]]
    return r


def files(d):
    """Every file under d with its bytes, but report.json/report.md (they hold wall times)."""
    out = {}
    for root, _, names in os.walk(d):
        for n in names:
            if not n.startswith("report."):
                p = os.path.join(root, n)
                out[os.path.relpath(p, d)] = open(p, "rb").read()
    return out


@pytest.fixture(scope="module")
def serial(scans, tmp_path_factory):
    """Serial layermesh.pipeline runs of the good scans, into the directories batch names."""
    out = tmp_path_factory.mktemp("serial")
    dirs = lm.batch.out_dirs(scans, out)
    assert [os.path.basename(d) for d in dirs] == ["small8000", "CesiumMan", "small8000-2", "broken"]
    return {s: (d, lm.pipeline(s, d, **OPTS).json) for s, d in zip(scans[:3], dirs)}


def check(results, scans, serial, out, killed=0):
    """The first three results equal the serial runs, the fourth is the corrupt scan's
    failure; `killed` more are tasks whose worker died."""
    assert [r.scan for r in results[:4]] == scans  # input order, whatever finished first
    for r in results[:3]:
        assert r.ok and r.error is None and r.seconds > 0, r
        ref_dir, ref = serial[r.scan]
        assert without_times(r.report) == without_times(ref)
        assert without_times(json.load(open(os.path.join(r.out_dir, "report.json")))) == without_times(ref)
        got, want = files(r.out_dir), files(ref_dir)
        assert sorted(got) == sorted(want) and len(got) > 10
        assert got == want, [f for f in got if got[f] != want[f]]
    bad = results[3]
    assert not bad.ok and bad.report is None and bad.error_type == "ParseError" and bad.stage == "load"
    assert "broken.ply" in bad.error and "element vertex has no property x" in bad.error, bad.error
    assert not os.path.exists(bad.out_dir)
    summary = json.load(open(os.path.join(out, "batch.json")))
    assert (summary["ok"], summary["failed"]) == (3, 1 + killed)
    assert [(s["scan"], s["status"], s["out_dir"]) for s in summary["scans"]] == [
        (r.scan, "ok" if r.ok else "failed", r.out_dir) for r in results]
    assert summary["scans"][3]["error"] == bad.error and summary["scans"][3]["stage"] == "load"


class Sabotaged:
    """A Dask client whose task for `doomed` kills its worker process instead of running, once
    every task submitted before it has finished (so its death takes no other task with it:
    a result it held is recomputed elsewhere)."""

    def __init__(self, client, doomed):
        self.client, self.doomed, self.scheduler, self.submitted = client, doomed, client.scheduler, []

    def submit(self, fn, scan, *args, **kwargs):
        if scan == self.doomed:
            return self.client.submit(lambda *earlier: os._exit(1), *self.submitted, **kwargs)
        self.submitted.append(self.client.submit(fn, scan, *args, **kwargs))
        return self.submitted[-1]


def test_batch_on_a_dask_local_cluster_equals_serial_runs(scans, serial, tmp_path):
    import dask
    import distributed  # a test dependency (scripts/test-all.sh installs dask and distributed)

    doomed = str(tmp_path / "doomed.obj")  # its task kills its worker: a KilledWorker result
    seen = []
    # No retries: the doomed task fails at its worker's first death.
    config = {"distributed.scheduler.allowed-failures": 0}
    with dask.config.set(config), \
            distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=":0",
                                     silence_logs=logging.CRITICAL) as cluster, \
            distributed.Client(cluster) as client:
        assert len(set(client.run(os.getpid).values())) == 2  # two worker processes
        results = lm.batch.run(scans + [doomed], tmp_path / "out", client=Sabotaged(client, doomed),
                               progress=seen.append, **OPTS)
    check(results, scans, serial, tmp_path / "out", killed=1)
    assert results[4].error_type == "KilledWorker" and results[4].report is None, results[4]
    assert sorted(r.scan for r in seen) == sorted(scans + [doomed])


def test_batch_in_a_process_pool_equals_serial_runs(scans, serial, tmp_path):
    seen = []
    results = lm.batch.run(scans, tmp_path, max_workers=2, progress=seen.append, **OPTS)
    check(results, scans, serial, tmp_path)
    assert len(seen) == 4


def test_batch_refuses_unknown_options_before_running(scans, tmp_path):
    with pytest.raises(lm.InvalidArgument, match="unknown option 'fcaes'"):
        lm.batch.run(scans, tmp_path / "o", fcaes=10)
    assert not (tmp_path / "o").exists()
    assert lm.batch.run([], tmp_path / "empty") == []


def test_importing_layermesh_leaves_batch_unimported():
    """layermesh.batch (multiprocessing, concurrent.futures) is imported on first use only:
    imported with the package, it crashed Blender's Python at exit (the add-on test's exit
    status 139)."""
    import subprocess
    import sys

    code = "import sys, layermesh; print('layermesh.batch' in sys.modules, callable(layermesh.batch.run))"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.split() == ["False", "True"], out
