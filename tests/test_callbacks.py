"""The TensorBoard callbacks, driven by a real Lightning ``Trainer`` with a tiny fake model; the event file
is read back to check what a user would see in TensorBoard."""

from __future__ import annotations

import csv
import io
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import lightning.pytorch as pl
import pytest
import torch
from hydra import compose, initialize_config_dir
from hydra.utils import instantiate
from lightning.pytorch.callbacks import LearningRateMonitor, ModelCheckpoint
from lightning.pytorch.loggers import CSVLogger, TensorBoardLogger
from tensorboard.backend.event_processing.event_accumulator import EventAccumulator
from tensorboard.plugins.custom_scalar import layout_pb2
from torch import Tensor
from torch.utils.data import DataLoader

from undemon.callbacks import (
    ImageGrids,
    MetricTable,
    ReconstructionCurves,
    RunClock,
    TrajectoryPlot,
    reconstruction_grids,
)
from undemon.errors import DataError
from undemon.progress import StepProgress
from undemon.report import DEPTH_METRIC_NAMES, label

H, W, BATCH = 16, 32, 3
METRIC_KEYS = list(DEPTH_METRIC_NAMES)


class FakeUnDEMoN(pl.LightningModule):
    """Stands in for ``undemon.model.UnDEMoN``: the same logged names and ``reconstruct`` contract.

    The metrics are deterministic functions of the step so the test can predict the table.
    """

    def __init__(self, dis: bool = True, pose: bool = True) -> None:
        super().__init__()
        self.dis, self.pose = dis, pose
        self.net = torch.nn.Conv2d(3, 2, 3, padding=1)

    def _recon_losses(self, batch: dict[str, Tensor], stage: str) -> Tensor:
        bis = (self.net(batch["left"]).mean() - batch["right"].mean()).abs()
        self.log(f"{stage}/recon_bis", bis)
        if self.dis:
            self.log(f"{stage}/recon_dis", 0.5 * bis)
        return bis

    def training_step(self, batch: dict[str, Tensor], batch_idx: int) -> Tensor:
        loss = self._recon_losses(batch, "train")
        for name in ("L1ap", "L2ap", "L3ap", "Lds", "Llr", "total"):
            self.log(f"train/{name}", loss)
        return loss

    def _log_metrics(self, stage: str) -> None:
        # One distinct, known value per metric and step: value = (index + 1) / 10 + global_step.
        for i, key in enumerate(METRIC_KEYS):
            self.log(f"{stage}/{key}", (i + 1) / 10 + self.global_step)

    def validation_step(self, batch: dict[str, Tensor], batch_idx: int) -> None:
        self._recon_losses(batch, "val")

    # Depth metrics are logged at epoch end (as a torchmetrics compute() would be), which Lightning runs
    # after the callbacks' epoch-end hooks: MetricTable must still see them.
    def on_validation_epoch_end(self) -> None:
        self._log_metrics("val")

    def test_step(self, batch: dict[str, Tensor], batch_idx: int) -> None:
        pass

    def on_test_epoch_end(self) -> None:
        self._log_metrics("test")

    @torch.no_grad()
    def reconstruct(self, batch: dict[str, Any]) -> dict[str, Tensor]:
        left, right = batch["left"], batch["right"]
        disp = torch.sigmoid(self.net(left)) * 0.3
        out = {
            "target_left": left,
            "target_right": right,
            "bis_left": right.flip(-1),
            "bis_right": left.flip(-1),
            "disp_left": disp[:, :1],
            "disp_right": disp[:, 1:],
        }
        if self.dis:
            out |= {"dis_left": 0.5 * left, "dis_right": 0.5 * right}
        if self.pose:
            out |= {"temporal_target": left, "temporal_recon": left.roll(1, dims=-1)}
        return out

    def configure_optimizers(self) -> torch.optim.Optimizer:
        return torch.optim.SGD(self.parameters(), lr=0.01)


def _loader(n: int) -> DataLoader:
    g = torch.Generator().manual_seed(0)
    samples = [
        {"left": torch.rand(3, H, W, generator=g), "right": torch.rand(3, H, W, generator=g), "index": i}
        for i in range(n)
    ]
    return DataLoader(samples, batch_size=BATCH)


def _fit(
    root: Path, model: FakeUnDEMoN, callbacks: list[pl.Callback], logger: Any, test: bool = False
) -> pl.Trainer:
    trainer = pl.Trainer(
        default_root_dir=root,
        accelerator="cpu",
        max_epochs=2,
        limit_train_batches=2,
        limit_val_batches=1,
        num_sanity_val_steps=1,
        logger=logger,
        callbacks=callbacks,
        enable_checkpointing=False,
        enable_progress_bar=False,
        enable_model_summary=False,
        log_every_n_steps=1,
    )
    trainer.fit(model, _loader(2 * BATCH), _loader(BATCH))
    if test:
        trainer.test(model, _loader(BATCH), verbose=False)
    return trainer


def _events(log_dir: str) -> EventAccumulator:
    acc = EventAccumulator(log_dir, size_guidance={"images": 0, "tensors": 0, "scalars": 0})
    acc.Reload()
    return acc


def _text(acc: EventAccumulator, tag: str) -> list[tuple[int, str]]:
    # SummaryWriter.add_text stores its markdown under "<tag>/text_summary".
    return [(e.step, e.tensor_proto.string_val[0].decode()) for e in acc.Tensors(f"{tag}/text_summary")]


def _callbacks() -> list[pl.Callback]:
    return [ReconstructionCurves(), ImageGrids(every_n_epochs=1, max_images=2), MetricTable()]


def test_event_file_has_curves_layout_grids_and_metric_table(tmp_path: Path) -> None:
    logger = TensorBoardLogger(tmp_path, name="tb")
    _fit(
        tmp_path,
        FakeUnDEMoN(),
        [*_callbacks(), ImageGrids(every_n_epochs=2, tag_prefix="every2")],
        logger,
        test=True,
    )
    acc = _events(logger.log_dir)
    tags = acc.Tags()

    # The two curves are separate scalars, drawn together by the custom-scalars layout.
    for stage in ("train", "val"):
        for name in ("recon_bis", "recon_dis"):
            assert f"{stage}/{name}" in tags["scalars"]
    layout = layout_pb2.Layout()
    layout.ParseFromString(acc.Tensors("custom_scalars__config__")[0].tensor_proto.string_val[0])
    charts = {c.title: list(c.multiline.tag) for cat in layout.category for c in cat.chart}
    assert charts == {
        "train": ["^train/recon_bis$", "^train/recon_dis$"],
        "val": ["^val/recon_bis$", "^val/recon_dis$"],
    }

    # Figures 4 and 6: one grid per view (6 rows) and a temporal grid (3 rows), 2 columns each, at the
    # global step of both validations (sanity check excluded).
    def size(rows: int, cols: int) -> tuple[int, int]:
        return rows * (H + 2) + 2, cols * (W + 2) + 2

    expected = {
        "val_images/left": size(6, 2),
        "val_images/right": size(6, 2),
        "val_images/temporal": size(3, 2),
    }
    assert set(tags["images"]) == set(expected) | {"every2/left", "every2/right", "every2/temporal"}
    for tag, (height, width) in expected.items():
        events = acc.Images(tag)
        assert [e.step for e in events] == [2, 4]
        assert all((e.height, e.width) == (height, width) for e in events)
    assert "DISNet reconstruction" in _text(acc, "val_images/legend")[0][1]

    # Metric table text: one per validation, plus the test one; header in the paper's order.
    val_tables = _text(acc, "val/metric_table")
    assert [step for step, _ in val_tables] == [2, 4]
    header = val_tables[0][1].splitlines()[0]
    assert [c.strip() for c in header.strip("|").split("|")][3:] == [label(k) for k in DEPTH_METRIC_NAMES]
    assert "2.1000" in val_tables[0][1]  # abs_rel logged at step 2 = 0.1 + 2
    assert [step for step, _ in _text(acc, "test/metric_table")] == [4]

    with (tmp_path / "metrics_table.csv").open() as f:
        rows = list(csv.DictReader(f))
    assert [(r["stage"], r["epoch"], r["step"]) for r in rows] == [
        ("val", "0", "2"),
        ("val", "1", "4"),
        ("test", "2", "4"),
    ]
    for r in rows:
        assert [float(r[k]) for k in METRIC_KEYS] == pytest.approx(
            [(i + 1) / 10 + int(r["step"]) for i in range(7)]
        )
    md = (tmp_path / "metrics_table.md").read_text().splitlines()
    assert len(md) == 2 + 3 and md[-1].startswith("| test") and "4.7000" in md[-1]

    # The every-2nd-validation grids only exist at the second validation.
    assert [e.step for e in acc.Images("every2/left")] == [4]


class _NoValidationData(pl.LightningDataModule):
    """Training batches and an empty validation list, as StereoDataModule gives for a stereo folder."""

    def train_dataloader(self) -> DataLoader:
        return _loader(2 * BATCH)

    def val_dataloader(self) -> list:
        return []


@pytest.mark.parametrize("every", [None, 1])
def test_without_validation_the_grids_show_a_fixed_training_batch(tmp_path: Path, every: int | None) -> None:
    logger = TensorBoardLogger(tmp_path, name="tb")
    trainer = pl.Trainer(
        default_root_dir=tmp_path,
        accelerator="cpu",
        max_epochs=2,
        limit_train_batches=2,
        logger=logger,
        callbacks=[ImageGrids(max_images=2, train_every_n_steps=every)],
        enable_checkpointing=False,
        enable_progress_bar=False,
        enable_model_summary=False,
        log_every_n_steps=1,
    )
    model = FakeUnDEMoN()
    trainer.fit(model, datamodule=_NoValidationData())
    acc = _events(logger.log_dir)
    assert set(acc.Tags()["images"]) == {"train_images/left", "train_images/right", "train_images/temporal"}
    # Each training epoch end (val_check_interval is a fraction of the epoch), or every step; the final
    # step once.
    steps = [2, 4] if every is None else [1, 2, 3, 4]
    assert [e.step for e in acc.Images("train_images/left")] == steps
    assert "DISNet reconstruction" in _text(acc, "train_images/legend")[0][1]
    # The fixed batch is the first samples of the training set, not augmented: row 0 is their left view.
    first = torch.stack([s["left"] for s in _loader(2 * BATCH).dataset[:2]])
    image = acc.Images("train_images/left")[-1]
    assert (image.height, image.width) == (6 * (H + 2) + 2, 2 * (W + 2) + 2)
    decoded = _decode_png(image.encoded_image_string)
    torch.testing.assert_close(decoded[:, 2 : 2 + H, 2 : 2 + W], first[0], atol=1 / 255, rtol=0)
    torch.testing.assert_close(decoded[:, 2 : 2 + H, W + 4 : 2 * W + 4], first[1], atol=1 / 255, rtol=0)


def test_with_validation_no_training_grids_are_logged(tmp_path: Path) -> None:
    logger = TensorBoardLogger(tmp_path, name="tb")
    _fit(tmp_path, FakeUnDEMoN(), [ImageGrids(max_images=2, train_every_n_steps=1)], logger)
    assert {t.split("/")[0] for t in _events(logger.log_dir).Tags()["images"]} == {"val_images"}


def _decode_png(data: bytes) -> Tensor:
    import numpy as np
    from PIL import Image

    with Image.open(io.BytesIO(data)) as img:
        array = np.asarray(img.convert("RGB"), dtype=np.float32) / 255.0
    return torch.from_numpy(array).permute(2, 0, 1)


def test_nothing_is_written_off_global_rank_zero(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    # As on rank 1 of a DDP run: the logger itself still writes (Lightning guards it), our callbacks not.
    monkeypatch.setattr(pl.Trainer, "is_global_zero", property(lambda self: False))
    logger = TensorBoardLogger(tmp_path, name="tb")
    _fit(tmp_path, FakeUnDEMoN(), _callbacks(), logger)
    tags = _events(logger.log_dir).Tags()
    assert "train/recon_bis" in tags["scalars"]
    assert tags["images"] == [] and tags["tensors"] == []
    assert not list(tmp_path.glob("metrics_table.*"))


def test_without_tensorboard_only_the_files_are_written(tmp_path: Path) -> None:
    _fit(tmp_path, FakeUnDEMoN(), _callbacks(), CSVLogger(tmp_path))
    assert (tmp_path / "metrics_table.csv").read_text().count("\nval,") == 2
    assert not list(tmp_path.rglob("events.out.tfevents.*"))


def test_grids_without_disnet_or_posenet_skip_those_rows() -> None:
    torch.manual_seed(0)
    batch = {"left": torch.rand(BATCH, 3, H, W), "right": torch.rand(BATCH, 3, H, W)}
    grids = reconstruction_grids(FakeUnDEMoN(dis=False, pose=False).reconstruct(batch), max_images=2)
    assert set(grids) == {"left", "right"}
    # 4 rows: target, BIS, disparity, |target - BIS|.
    assert grids["left"].shape == (3, 4 * (H + 2) + 2, 2 * (W + 2) + 2)
    full = reconstruction_grids(FakeUnDEMoN().reconstruct(batch))
    assert full["left"].shape == (3, 6 * (H + 2) + 2, BATCH * (W + 2) + 2)
    # Row 0 is the target itself; every row is in [0, 1], even an unbounded DISNet output.
    torch.testing.assert_close(full["left"][:, 2 : 2 + H, 2 : 2 + W], batch["left"][0])
    out = FakeUnDEMoN().reconstruct(batch)
    out["dis_left"] = out["dis_left"] * 5 - 2
    left = reconstruction_grids(out)["left"]
    assert 0.0 <= left.min() and left.max() <= 1.0


def test_image_grids_state_and_contract() -> None:
    grids = ImageGrids(every_n_epochs=3)
    grids._validations = 5
    restored = ImageGrids(every_n_epochs=3)
    restored.load_state_dict(grids.state_dict())
    assert restored.state_dict() == {"validations": 5}
    with pytest.raises(TypeError, match="reconstruct"):
        ImageGrids().setup(pl.Trainer(logger=False), pl.LightningModule(), "fit")
    with pytest.raises(ValueError):
        ImageGrids(every_n_epochs=0)


def _fake_trainer(root: Path, metrics: dict[str, float], step: int) -> Any:
    """Just what MetricTable reads from a Trainer."""
    return SimpleNamespace(
        is_global_zero=True,
        callback_metrics={k: torch.tensor(v) for k, v in metrics.items()},
        current_epoch=0,
        global_step=step,
        default_root_dir=str(root),
        loggers=[],
        sanity_checking=False,
    )


def test_metric_table_appends_to_an_existing_csv_and_checks_it(tmp_path: Path) -> None:
    metrics = {f"val/{k}": 0.5 for k in METRIC_KEYS}
    table = MetricTable(filename="t", output_dir=tmp_path / "run")
    table.on_validation_end(_fake_trainer(tmp_path, metrics, 10), pl.LightningModule())
    # A resumed run: a new callback object continues the same file.
    MetricTable(filename="t", output_dir=tmp_path / "run").on_validation_end(
        _fake_trainer(tmp_path, metrics, 20), pl.LightningModule()
    )
    table.on_test_end(
        _fake_trainer(tmp_path, {f"test/{k}": 0.5 for k in METRIC_KEYS}, 20), pl.LightningModule()
    )
    lines = (tmp_path / "run/t.csv").read_text().splitlines()
    assert lines[0] == "stage,epoch,step," + ",".join(METRIC_KEYS)
    assert [line.split(",")[:3:2] for line in lines[1:]] == [["val", "10"], ["val", "20"], ["test", "20"]]
    # Resumed from the step-10 checkpoint after the step-20 validation: step 20 is validated again.
    table.on_validation_end(_fake_trainer(tmp_path, {**metrics, "val/a3": 0.25}, 20), pl.LightningModule())
    lines = (tmp_path / "run/t.csv").read_text().splitlines()
    assert [line.split(",")[:3:2] for line in lines[1:]] == [["val", "10"], ["test", "20"], ["val", "20"]]
    assert lines[-1].endswith(",0.25")
    assert len((tmp_path / "run/t.md").read_text().splitlines()) == 2 + 3
    assert not list((tmp_path / "run").glob(".*"))  # no temp files left behind

    (tmp_path / "run/t.csv").write_text("epoch,loss\n")
    with pytest.raises(DataError, match=r"t\.csv: unexpected header"):
        table.on_validation_end(_fake_trainer(tmp_path, metrics, 30), pl.LightningModule())


def test_metric_table_skips_a_row_with_missing_metrics(tmp_path: Path) -> None:
    partial = {f"val/{k}": 0.5 for k in METRIC_KEYS[:-1]}
    with pytest.warns(UserWarning, match="val/a3"):
        MetricTable().on_validation_end(_fake_trainer(tmp_path, partial, 1), pl.LightningModule())
    assert not list(tmp_path.iterdir())


@pytest.mark.parametrize(
    ("dataset", "monitor", "expected_name"),
    [
        ("datasets.KittiRawDataset", "val/abs_rel", "step_0000040-abs_rel_0.1235.ckpt"),
        ("datasets.KittiOdometryDataset", "val/ate_aligned", "step_0000040-ate_aligned_0.1235.ckpt"),
        ("stereo_folder.StereoFolderDataset", "val/recon_bis", "step_0000040-recon_bis_0.1235.ckpt"),
    ],
)
def test_callback_configs_compose_and_instantiate(
    tmp_path: Path, dataset: str, monitor: str, expected_name: str
) -> None:
    import undemon.config  # noqa: F401  (registers the resolvers)

    conf = Path(__file__).resolve().parents[1] / "conf"
    with initialize_config_dir(config_dir=str(conf), version_base="1.3"):
        cfg = compose(
            overrides=[
                "+callbacks=default",
                f"+paths.output_dir={tmp_path}",
                f"+data.dataset._target_=undemon.data.{dataset}",
            ]
        )
        empty = compose(overrides=["+callbacks=none"])
    built = {name: instantiate(node) for name, node in cfg.callbacks.items()}
    assert {name: type(cb) for name, cb in built.items()} == {
        "model_checkpoint": ModelCheckpoint,
        "progress_bar": StepProgress,
        "lr_monitor": LearningRateMonitor,
        "reconstruction_curves": ReconstructionCurves,
        "image_grids": ImageGrids,
        "metric_table": MetricTable,
        "trajectory_plot": TrajectoryPlot,
        "run_clock": RunClock,
    }
    # The bar shows the metric the checkpoints are ranked by.
    assert built["progress_bar"].metric == monitor
    ckpt = built["model_checkpoint"]
    # The checkpoint ranks by the metric the dataset's ground truth gives (odometry: poses, no depth; a
    # stereo folder: none, the reconstruction loss).
    assert (ckpt.monitor, ckpt.mode, ckpt.save_top_k, ckpt.save_last) == (monitor, "min", 1, True)
    name = ckpt.format_checkpoint_name({"step": torch.tensor(40), monitor: torch.tensor(0.12345)})
    assert name == str(tmp_path / "checkpoints" / expected_name)
    assert built["metric_table"].output_dir == tmp_path
    # BIS and DISNet reconstruction losses in one chart each for train and val, the tags anchored as the
    # regular expressions the Custom Scalars plugin matches.
    assert built["reconstruction_curves"].layout() == {
        "reconstruction loss (BIS vs DIS)": {
            stage: ["Multiline", [f"^{stage}/recon_{k}$" for k in ("bis", "dis")]]
            for stage in ("train", "val")
        }
    }
    assert not empty.get("callbacks")


def test_metric_table_tabulates_pose_errors_on_odometry_data(tmp_path: Path) -> None:
    """Odometry validation logs pose errors and no depth metrics: those become the table's columns."""
    pose = {"val/ate_aligned": 0.125, "val/ate_metric": 0.5, "val/re": 0.0625, "val/ate_aligned_std": 0.1}
    MetricTable(filename="t", output_dir=tmp_path).on_validation_end(
        _fake_trainer(tmp_path, pose, 10), pl.LightningModule()
    )
    lines = (tmp_path / "t.csv").read_text().splitlines()
    assert lines == ["stage,epoch,step,ate_aligned,ate_metric,re", "val,0,10,0.125,0.5,0.0625"]
    assert "ATE (scale-aligned)" in (tmp_path / "t.md").read_text()


def test_run_clock_logs_growing_cpu_and_wall_seconds_at_each_validation(tmp_path: Path) -> None:
    """Each validation after the sanity check gets one ``time/cpu_seconds``, ``time/wall_seconds`` and
    ``time/validation_cpu_seconds`` point at the step of its ``val/`` metrics, positive and growing, the
    validations' part less than the whole: what benchmarks/time_to_quality.py reads."""
    logger = TensorBoardLogger(tmp_path, name="tb", version="")
    _fit(tmp_path, FakeUnDEMoN(), [RunClock()], logger)
    acc = _events(logger.log_dir)
    curves = {}
    # Two epochs: two validations after the sanity check, logged at the steps of their val/ metrics.
    val_steps = [e.step for e in acc.Scalars("val/abs_rel")]
    assert len(val_steps) == 2
    for tag in ("time/cpu_seconds", "time/validation_cpu_seconds", "time/wall_seconds"):
        points = [(e.step, e.value) for e in acc.Scalars(tag)]
        assert [step for step, _ in points] == val_steps, tag
        assert 0 < points[0][1] < points[1][1], tag
        curves[tag] = [v for _, v in points]
    validation, total = curves["time/validation_cpu_seconds"], curves["time/cpu_seconds"]
    assert all(v < c for v, c in zip(validation, total, strict=True))
