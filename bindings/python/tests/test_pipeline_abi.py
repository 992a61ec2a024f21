"""pipeline() against `layermesh pipeline --json`, and the ABI mirror (_abi.py) against the
header and the loaded library."""
import ctypes
import re
import subprocess
import sys

import pytest

import layermesh as lm
from layermesh import _abi, _ffi
from conftest import ROOT, cli_json

OPTS = dict(faces=700, level=1, metro_samples=20_000, fold_samples=10_000, picture_size=64, map_size=256)
FLAGS = ["--faces", 700, "--level", 1, "--metro-samples", 20_000, "--fold-samples", 10_000, "--picture-size", 64,
         "--map", 256]


def test_pipeline_equals_cli(small_path, tmp_path):
    seen = []
    rep = lm.pipeline(small_path, tmp_path / "py", progress=seen.append, **OPTS)
    js = rep.json
    ref = cli_json("pipeline", "--scan", small_path, "-o", tmp_path / "cli", *FLAGS)
    assert seen[-1] == 1.0
    assert rep.path == lm._abi.LM_PIPELINE_PATH_NO_TEMPLATE and js["path"] == ref["path"] == "no template"
    assert rep.control_triangles == 700 and rep.level == 1 and rep.map_size == 256
    assert js["options"] == ref["options"]
    assert js["levels"] == ref["levels"]  # every level's Metro, bit-identical
    assert js["sizes"] == ref["sizes"]
    top = ref["levels"][-1]["metro"]
    # The struct's forward is "samples on the scan" = the CLI's backward of `metro SCAN LEVEL`.
    assert rep.hausdorff == top["hausdorff"] and rep.diagonal == top["diagonal"]
    assert {rep.forward.mean, rep.backward.mean} == {top["forward"]["mean"], top["backward"]["mean"]}
    assert rep.model_glb_bytes == js["sizes"]["model_glb"] > 0
    assert rep.file_count == len(js["files"]) and (tmp_path / "py" / "model.glb").is_file()


def test_pipeline_errors(small_path, tmp_path):
    with pytest.raises(lm.IoError, match="stage 'load'"):
        lm.pipeline(tmp_path / "missing.ply", tmp_path / "o1")
    assert not (tmp_path / "o1").exists()
    with pytest.raises(lm.InvalidArgument, match="unknown option 'fcaes'"):
        lm.pipeline(small_path, tmp_path / "o2", fcaes=10)
    with pytest.raises(lm.InvalidArgument, match="options"):
        lm.pipeline(small_path, tmp_path / "o3", faces=1)
    with pytest.raises(lm.CancelledError):
        lm.pipeline(small_path, tmp_path / "o4", progress=lambda f: f > 0.05, **OPTS)
    assert not (tmp_path / "o4").exists()  # a cancelled run writes nothing


def test_abi_mirror_is_up_to_date():
    """_abi.py is what tools/gen_abi.py makes of include/layermesh.h."""
    r = subprocess.run([sys.executable, str(ROOT / "bindings" / "python" / "tools" / "gen_abi.py"), "--check"],
                       capture_output=True, text=True)
    assert r.returncode == 0, r.stderr


def test_every_function_is_bound_and_structs_match_the_library():
    header = (ROOT / "include" / "layermesh.h").read_text()
    declared = set(re.findall(r"\b(lm_[a-z0-9_]+)\s*\(", header.split('extern "C" {', 1)[1]))
    assert declared == set(_abi.FUNCTIONS)
    for name in _abi.FUNCTIONS:
        assert getattr(_ffi.lib, name).argtypes is not None
    for fn in [n for n in _abi.FUNCTIONS if n.endswith("_options_default")]:
        o = getattr(_ffi.lib, fn)()
        assert o.size == ctypes.sizeof(type(o)), fn
    assert _ffi.lib.lm_abi_version() == _abi.LM_ABI_VERSION
    # A float constant of the header reaches the mirror: the pipeline's automatic PNG step.
    assert _ffi.lib.lm_pipeline_options_default().map_step == _abi.LM_MAP_STEP_AUTO == -1.0


def test_error_classes_follow_the_status_enum():
    statuses = {k: v for k, v in vars(_abi).items() if k.startswith("LM_STATUS_") and k != "LM_STATUS_OK"}
    assert len(statuses) == len(_ffi.STATUS_CLASSES) == 13
    for cname, value in statuses.items():
        cls = _ffi.STATUS_CLASSES[value]
        assert issubclass(cls, lm.Error) and cls.status == value
        assert getattr(lm, cls.__name__) is cls
        assert _ffi.lib.lm_status_name(value).decode() == cname
    assert lm.InvalidMesh.status == 3 and lm.ParseError.status == 11 and lm.IoError.status == 10
    assert issubclass(lm.IoError, OSError) and issubclass(lm.OutOfMemory, MemoryError)
