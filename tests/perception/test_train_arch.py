"""The RT-DETR's architecture (tiny | r18 | l) and the training device (issue 10): options, errors, configs.

The larger RT-DETRs are ready to train where a GPU is lent (scripts/device_train_rtdetr.py); here their options
and errors are checked, their configs are built offline, and the trainer's wiring is checked with a stand-in
for ultralytics' model (no training: that is test_detectors_training's smoke test, and the device script's).
"""

from __future__ import annotations

import json
import os
import socket

import pytest
from PIL import Image
from typer.testing import CliRunner

from sourceseek.cli import app
from sourceseek.errors import ConfigError
from sourceseek.perception.train_options import (RECIPES, RTDETR_ARCHS, DetectorTrainOptions, TrainError,
                                                 TrainOptionError, default_workers, rtdetr_config)


def test_default_arch_is_the_shipped_tiny_on_the_cpu():
    o = DetectorTrainOptions()
    assert o.arch is None and o.device == "cpu" and o.workers is None
    assert rtdetr_config(o.arch) == RECIPES["rtdetr"].config == "rtdetr-tiny.yaml"
    assert default_workers(o.device, cpu_count=16) == 0 and default_workers("0", cpu_count=16) == 8
    assert default_workers("0", cpu_count=2) == 2
    assert [rtdetr_config(a) for a in ("tiny", "r18", "l")] == ["rtdetr-tiny.yaml", "rtdetr-r18.yaml", "rtdetr-l.yaml"]


@pytest.mark.parametrize("given, device", [("cpu", "cpu"), ("CPU", "cpu"), ("0", "0"), ("cuda:0", "0"),
                                           ("cuda", "0"), (1, "1"), ("cuda:1", "1")])
def test_device_is_normalised(given, device):
    assert DetectorTrainOptions(device=given).device == device


@pytest.mark.parametrize("field, bad, problem", [("arch", "r50", "unknown RT-DETR architecture"),
                                                 ("arch", "", "unknown RT-DETR architecture"),
                                                 ("device", "tpu", "unknown torch device"),
                                                 ("device", "0,1", "unknown torch device"),
                                                 ("device", True, "unknown torch device"),
                                                 ("workers", -1, ">= 0")])
def test_bad_arch_or_device_names_the_field_and_the_fix(field, bad, problem):
    with pytest.raises(ConfigError) as err:
        DetectorTrainOptions(**{field: bad})
    assert err.value.field == field and problem in err.value.problem and err.value.fix, str(err.value)
    if field != "workers":  # an unusable architecture or device is also a TrainError
        assert isinstance(err.value, (TrainError, TrainOptionError))
    if field == "arch":
        assert all(a in err.value.fix for a in RTDETR_ARCHS) and "--arch" in err.value.fix
    if field == "device":
        assert "cpu" in err.value.fix and "cuda:0" in err.value.fix


@pytest.mark.parametrize("args, label, problem", [
    (["rtdetr", "--arch", "r50"], "arch (--arch)", "unknown RT-DETR architecture"),
    (["rtdetr", "--device", "tpu"], "device (--device)", "unknown torch device"),
    (["yolo", "--workers", "-2"], "workers (--workers)", ">= 0"),
])
def test_cli_refuses_a_bad_arch_or_device_before_claiming_the_folder(tmp_path, args, label, problem):
    out = tmp_path / "run"
    r = CliRunner().invoke(app, ["train", *args, "--data", str(tmp_path), "--out", str(out)])
    assert r.exit_code == 2 and label in r.output and problem in r.output and "Fix:" in r.output, r.output
    assert not out.exists()


def test_cli_passes_arch_device_and_workers(tmp_path, monkeypatch):
    import sourceseek.perception.training as training

    seen = []
    monkeypatch.setattr(training, "train", lambda kind, *, data, out, options: seen.append(options))
    r = CliRunner().invoke(app, ["train", "rtdetr", "--data", str(tmp_path), "--out", str(tmp_path / "r"),
                                 "--arch", "r18", "--device", "cuda:0", "--workers", "4"])
    assert r.exit_code == 0, r.output
    assert seen.pop() == DetectorTrainOptions(arch="r18", device="0", workers=4)


# --------------------------------------------------------------------------- the trainer, torch needed


@pytest.fixture
def one_image_dataset(tmp_path):
    """The least `dataset_geometry` accepts: data.yaml and one 200 x 120 training image."""
    root = tmp_path / "data"
    (root / "images" / "train").mkdir(parents=True)
    Image.new("RGB", (200, 120)).save(root / "images" / "train" / "0.png")
    (root / "data.yaml").write_text(f"path: {root}\ntrain: images/train\nval: images/train\nnames: {{0: robot}}\n")
    return root


def test_gpu_refused_where_torch_sees_none(one_image_dataset, tmp_path, monkeypatch):
    torch = pytest.importorskip("torch")
    from sourceseek.perception.training import check_device, train_detector

    monkeypatch.setattr(torch.cuda, "is_available", lambda: False)
    assert check_device("cpu") == "cpu"
    with pytest.raises(TrainError) as err:
        check_device("0")
    assert err.value.field == "device" and "is_available() is False" in err.value.problem
    assert "device='cpu'" in err.value.fix and "--device cpu" in err.value.fix
    with pytest.raises(TrainError) as err:  # before ultralytics is configured or any folder is made
        train_detector("rtdetr", data=one_image_dataset, out=tmp_path / "run", arch="r18", device="cuda:0")
    assert err.value.field == "device" and not (tmp_path / "run").exists()
    monkeypatch.setattr(torch.cuda, "is_available", lambda: True)
    monkeypatch.setattr(torch.cuda, "device_count", lambda: 1)
    with pytest.raises(TrainError) as err:
        check_device("1")
    assert err.value.field == "device" and "sees 1 GPU" in err.value.problem


class _StandIn:
    """Records what train_detector builds and passes to ultralytics; trains nothing."""

    built: list = []

    def __init__(self, cfg):
        self.cfg = cfg
        self.train_args = None
        _StandIn.built.append(self)

    def add_callback(self, *_):
        pass

    def train(self, **kwargs):
        self.train_args = kwargs


@pytest.mark.parametrize("arch, device", [(None, "cpu"), ("r18", "cpu"), ("l", "0"), ("tiny", "cuda:0")])
def test_trainer_builds_the_arch_on_the_device_and_records_both(one_image_dataset, tmp_path, monkeypatch, arch,
                                                                device):
    torch = pytest.importorskip("torch")
    pytest.importorskip("ultralytics")
    import sourceseek.perception.training as training

    monkeypatch.setattr(torch.cuda, "is_available", lambda: True)
    monkeypatch.setattr(torch.cuda, "device_count", lambda: 1)
    monkeypatch.setattr(torch.cuda, "get_device_name", lambda i: "Stand-in GPU")
    monkeypatch.setattr(training, "_model_class", lambda kind: _StandIn)
    _StandIn.built.clear()
    with pytest.raises(TrainError, match="produced no weights"):  # the stand-in wrote no checkpoint
        training.train_detector("rtdetr", data=one_image_dataset, out=tmp_path / "run", arch=arch, device=device,
                                config_dir=tmp_path / "cfg", export=False)
    (model,) = _StandIn.built
    want = RTDETR_ARCHS[arch or "tiny"]
    assert os.path.basename(model.cfg) == want and os.path.isfile(model.cfg)
    gpu = device != "cpu"
    assert model.train_args["device"] == ("0" if gpu else "cpu")
    assert model.train_args["workers"] == (min(8, os.cpu_count() or 1) if gpu else 0)
    assert model.train_args["pretrained"] is False and model.train_args["amp"] is False
    assert model.train_args["imgsz"] == RECIPES["rtdetr"].imgsz  # the same letterboxed input for every arch
    assert model.train_args["trainer"] is not None  # the letterbox trainer
    state = json.loads((tmp_path / "run" / "rtdetr" / "sourceseek_train.json").read_text())
    assert state["arch"] == (arch or "tiny") and state["config"] == want
    assert state["devices"][-1]["device"] == ("cuda:0 Stand-in GPU" if gpu else "cpu")
    assert state["devices"][-1]["torch"] == torch.__version__  # the device machine's torch is not our pinned one
    info = training._train_info("rtdetr", {}, state, 160)
    assert info["arch"] == (arch or "tiny") and info["config"] == want and info["device"] == state["devices"][0]["device"]
    # the run keeps its architecture: another one in the same folder is refused, naming the field
    other = "l" if (arch or "tiny") != "l" else "r18"
    with pytest.raises(TrainError) as err:
        training.train_detector("rtdetr", data=one_image_dataset, out=tmp_path / "run", arch=other,
                                config_dir=tmp_path / "cfg", export=False)
    assert err.value.field == "arch" and f"--arch {arch or 'tiny'}" in err.value.fix


def test_arch_is_an_rtdetr_option(one_image_dataset, tmp_path, monkeypatch):
    pytest.importorskip("torch")
    pytest.importorskip("ultralytics")
    import sourceseek.perception.training as training

    monkeypatch.setattr(training, "_model_class", lambda kind: _StandIn)
    with pytest.raises(TrainError) as err:
        training.train_detector("yolo", data=one_image_dataset, out=tmp_path / "run", arch="r18",
                                config_dir=tmp_path / "cfg")
    assert err.value.field == "arch" and "yolo" in err.value.fix


# --------------------------------------------------------------------------- the configs, built offline


@pytest.fixture(scope="module")
def built_archs(tmp_path_factory):
    pytest.importorskip("torch")
    pytest.importorskip("ultralytics")
    from sourceseek.perception.training import CONFIGS_DIR, configure_ultralytics

    configure_ultralytics(tmp_path_factory.mktemp("ultralytics_cfg"))
    from ultralytics import RTDETR

    real_connect = socket.socket.connect

    def no_network(self, address, *a, **k):  # building a config must not reach for the network
        if self.family in (socket.AF_INET, socket.AF_INET6):
            raise AssertionError(f"network access while building a config: {address}")
        return real_connect(self, address, *a, **k)

    socket.socket.connect = no_network
    try:
        return {a: RTDETR(str(CONFIGS_DIR / cfg)).model for a, cfg in RTDETR_ARCHS.items()}
    finally:
        socket.socket.connect = real_connect


def test_each_config_builds_offline_with_one_class(built_archs):
    import torch

    threads = torch.get_num_threads()
    torch.set_num_threads(1)  # two threads on a shared 2-core machine spin against each other: 20x slower
    try:
        _forward_each(built_archs)
    finally:
        torch.set_num_threads(threads)


def _forward_each(built_archs):
    import torch

    for arch, model in built_archs.items():
        assert model.yaml["nc"] == 1 and model.model[-1].nc == 1, arch
        model.eval()
        with torch.no_grad():
            y = model(torch.zeros(1, 3, 128, 160))  # the letterboxed serving input
        out = y[0] if isinstance(y, (tuple, list)) else y
        # (B, queries, 6): box, score, class, one query each (300 for r18 and l, as upstream; tiny 100)
        assert tuple(out.shape) == (1, model.model[-1].num_queries, 6), (arch, out.shape)
    assert [built_archs[a].model[-1].num_queries for a in ("tiny", "r18", "l")] == [100, 300, 300]


def test_param_counts_are_in_range(built_archs):
    n = {a: sum(p.numel() for p in m.parameters()) for a, m in built_archs.items()}
    assert 3.0e6 < n["tiny"] < 4.5e6  # the shipped RT-DETR-tiny: 3,596,569 in its ONNX graph
    assert 15e6 < n["r18"] < 30e6  # RT-DETR-R18 is ~20 M with 80 classes
    assert 25e6 < n["l"] < 40e6  # RT-DETR-l is 32 M with 80 classes
    assert n["tiny"] < n["r18"] < n["l"]
