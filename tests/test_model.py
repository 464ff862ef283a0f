"""The UnDEMoN LightningModule: which nets exist, losses, gradients, lr schedule, guard, checkpoints."""

from __future__ import annotations

import math
from pathlib import Path
from types import SimpleNamespace

import pytest
import torch
from lightning.pytorch import Trainer
from lightning.pytorch.loggers import Logger
from model_configs import model_config
from torch.utils.data import DataLoader, Dataset

from undemon.config import OptimConfig
from undemon.errors import ConfigError, UndemonError
from undemon.geometry import image_pyramid
from undemon.model import NonFiniteLossError, StepDecay, UnDEMoN
from undemon.probe import DisparityGradients, term_gradients

H, W = 64, 64
NETS = {"d": ["dispnet"], "d_dis": ["dispnet", "disnet"], "d_dis_p": ["dispnet", "disnet", "posenet"]}


def make_model(name: str = "d_dis_p", *overrides: str, num_frames: int = 3, **fields) -> UnDEMoN:
    """A shipped ablation (``conf/model/<name>.yaml``) with Hydra ``overrides`` and ``fields`` replaced."""
    cfg = model_config(name, *overrides, init_disp=0.03, **fields)
    return UnDEMoN(cfg, height=H, width=W, num_frames=num_frames)


def make_batch(b: int = 2, n_src: int = 2, seed: int = 0, h: int = H, w: int = W) -> dict:
    g = torch.Generator().manual_seed(seed)
    K = torch.tensor([[0.58 * w, 0.0, w / 2], [0.0, 1.92 * h, h / 2], [0.0, 0.0, 1.0]])
    return {
        "left": torch.rand(b, 3, h, w, generator=g),
        "right": torch.rand(b, 3, h, w, generator=g),
        "sources": torch.rand(b, n_src, 3, h, w, generator=g),
        "K": K.expand(b, 3, 3).clone(),
        "baseline": torch.full((b,), 0.54),
        "index": torch.arange(b),
    }


def param_prefixes(model: UnDEMoN) -> set[str]:
    return {name.split(".")[0] for name, _ in model.named_parameters()}


@pytest.mark.parametrize("name", ["d", "d_dis", "d_dis_p"])
def test_only_the_configured_nets_exist(name: str) -> None:
    model = make_model(name)
    assert param_prefixes(model) == set(NETS[name])
    assert hasattr(model, "disnet") == ("disnet" in NETS[name])
    assert hasattr(model, "posenet") == ("posenet" in NETS[name])
    assert list(model.nets()) == NETS[name]
    # Nothing is stored in the state dict but the nets' weights.
    assert {k.split(".")[0] for k in model.state_dict()} == set(NETS[name])


@pytest.mark.parametrize("name", ["d", "d_dis", "d_dis_p"])
def test_one_param_group_per_net_with_its_lr_multiplier(name: str) -> None:
    optim = OptimConfig(lr=2e-4, total_steps=10)
    optim.lr_mult.disnet = 0.5
    optim.lr_mult.posenet = 2.0
    model = make_model(name, optim=optim)
    opt_cfg = model.configure_optimizers()
    optimizer = opt_cfg["optimizer"]
    assert isinstance(optimizer, torch.optim.Adam)
    groups = optimizer.param_groups
    assert [g["name"] for g in groups] == NETS[name]
    expected_lr = {"dispnet": 2e-4, "disnet": 1e-4, "posenet": 4e-4}
    for group in groups:
        net = getattr(model, group["name"])
        assert {id(p) for p in group["params"]} == {id(p) for p in net.parameters()}
        assert group["lr"] == pytest.approx(expected_lr[group["name"]])
        assert group["betas"] == (0.9, 0.99)
    assert opt_cfg["lr_scheduler"]["interval"] == "step"


def test_lr_halves_at_three_and_four_fifths_of_max_steps() -> None:
    model = make_model("d")
    model._trainer = SimpleNamespace(max_steps=100, estimated_stepping_batches=float("inf"))
    opt_cfg = model.configure_optimizers()
    optimizer, scheduler = opt_cfg["optimizer"], opt_cfg["lr_scheduler"]["scheduler"]
    lrs = []
    for _ in range(100):
        lrs.append(optimizer.param_groups[0]["lr"])
        optimizer.step()
        scheduler.step()
    base = 1e-4
    assert lrs[0] == pytest.approx(base) and lrs[59] == pytest.approx(base)
    assert lrs[60] == pytest.approx(base / 2) and lrs[79] == pytest.approx(base / 2)
    assert lrs[80] == pytest.approx(base / 4) and lrs[99] == pytest.approx(base / 4)
    assert sorted(set(lrs), reverse=True) == pytest.approx([base, base / 2, base / 4])


def test_lr_schedule_falls_back_to_the_estimated_steps() -> None:
    model = make_model("d")
    model._trainer = SimpleNamespace(max_steps=-1, estimated_stepping_batches=50)
    assert model.total_steps() == 50
    model._trainer = SimpleNamespace(max_steps=-1, estimated_stepping_batches=float("inf"))
    with pytest.raises(UndemonError):
        model.total_steps()
    assert StepDecay([6, 8], 0.5)(7) == 0.5


@pytest.mark.parametrize("name", ["d", "d_dis", "d_dis_p"])
def test_loss_terms_per_model(name: str) -> None:
    model = make_model(name)
    total, logs = model.compute_losses(make_batch())
    expected = {"L1ap", "Lds", "Llr", "total", "recon_bis"}
    if "disnet" in NETS[name]:
        expected |= {"L2ap", "recon_dis"}
    if "posenet" in NETS[name]:
        expected |= {"L3ap"}
    assert set(logs) == expected
    assert total.ndim == 0 and torch.isfinite(total)
    parts = sum(v for k, v in logs.items() if k.startswith("L"))
    assert float(parts) == pytest.approx(float(total.detach()), rel=1e-5)


def test_total_loss_reaches_every_parameter_of_the_three_nets() -> None:
    torch.manual_seed(0)
    model = make_model("d_dis_p")
    total, _ = model.compute_losses(make_batch(b=2))
    total.backward()
    for name, p in model.named_parameters():
        assert p.grad is not None, f"no gradient for {name}"
        assert torch.isfinite(p.grad).all(), name
    # DISNet's loss also trains DispNet (through the disparity channel) and the temporal loss trains it
    # and PoseNet: every net gets a non-zero gradient.
    for net in ("dispnet", "disnet", "posenet"):
        norm = sum(float(p.grad.abs().sum()) for n, p in model.named_parameters() if n.startswith(net))
        assert norm > 0, net


def test_term_weights_switch_terms() -> None:
    model = make_model("d_dis", "model.loss.terms.L2ap.weight=0.0")
    _, logs = model.compute_losses(make_batch())
    assert float(logs["L2ap"]) == 0.0


def _constant_disparity(model: UnDEMoN, value: float) -> None:
    def forward(x: torch.Tensor) -> tuple[torch.Tensor, ...]:
        b, _, h, w = x.shape
        return tuple(torch.full((b, 2, h // 2**s, w // 2**s), value) for s in range(4))

    model.dispnet.forward = forward  # type: ignore[method-assign]


def test_bilinear_sampler_reconstruction_uses_the_design_sign_convention() -> None:
    """right(x) = left(x + k): the right view of a fronto-parallel plane at disparity k/W."""
    k = 4
    g = torch.Generator().manual_seed(0)
    base = torch.rand(1, 3, H, W + k, generator=g)
    batch = make_batch(b=1)
    batch["left"], batch["right"] = base[..., :W], base[..., k : k + W]
    good, bad = make_model("d"), make_model("d")
    _constant_disparity(good, k / W)
    _constant_disparity(bad, -k / W + 0.3)  # any other disparity
    recon = good.reconstruct(batch)
    assert torch.allclose(recon["bis_left"][..., k:], batch["left"][..., k:], atol=1e-5)
    assert torch.allclose(recon["bis_right"][..., : W - k], batch["right"][..., : W - k], atol=1e-5)
    _, logs_good = good.compute_losses(batch)
    _, logs_bad = bad.compute_losses(batch)
    assert float(logs_good["recon_bis"]) < 0.5 * float(logs_bad["recon_bis"])


def test_temporal_warp_with_identity_motion_reproduces_the_source() -> None:
    model = make_model("d_dis_p")
    _constant_disparity(model, 0.05)
    batch = make_batch(b=2)
    model.posenet.forward = lambda x: torch.zeros(x.shape[0], 2, 6)  # type: ignore[method-assign]
    inputs = model.loss_inputs(batch)
    sources = batch["sources"].flatten(0, 1)
    for s, src in enumerate(image_pyramid(sources, 4)):
        warped, valid = (t.flatten(0, 1) for t in inputs.temporal(s))
        assert warped.shape == src.shape
        assert valid.float().mean() > 0.9
        assert torch.allclose(warped * valid, src * valid, atol=1e-4)


@pytest.mark.parametrize("name", ["d", "d_dis", "d_dis_p"])
def test_reconstruct_keys_and_shapes(name: str) -> None:
    model = make_model(name)
    out = model.reconstruct(make_batch(b=2))
    keys = {"target_left", "target_right", "bis_left", "bis_right", "disp_left", "disp_right"}
    if "disnet" in NETS[name]:
        keys |= {"dis_left", "dis_right"}
    if "posenet" in NETS[name]:
        keys |= {"temporal_target", "temporal_recon"}
    assert set(out) == keys
    for key, value in out.items():
        assert not value.requires_grad
        assert value.shape == ((2, 1, H, W) if key.startswith("disp") else (2, 3, H, W)), key


def test_reconstruct_without_sources_skips_the_temporal_view() -> None:
    batch = make_batch()
    del batch["sources"]
    assert "temporal_recon" not in make_model("d_dis_p").reconstruct(batch)


def test_posenet_needs_two_frames() -> None:
    with pytest.raises(ConfigError) as info:
        make_model("d_dis_p", num_frames=1)
    assert info.value.key == "data.num_frames"
    make_model("d_dis", num_frames=1)


# ------------------------------------------------------------------------------ with a Trainer
class Batches(Dataset):
    """Random training batches; the samples listed in ``nan`` have NaN images."""

    def __init__(self, n: int, nan: set[int] = frozenset()) -> None:  # type: ignore[assignment]
        self.n, self.nan = n, nan

    def __len__(self) -> int:
        return self.n

    def __getitem__(self, i: int) -> dict:
        sample = {k: v[0] for k, v in make_batch(b=1, seed=i).items()}
        sample["index"] = torch.tensor(i)
        if i in self.nan:
            sample["left"] = torch.full_like(sample["left"], float("nan"))
        return sample


def _trainer(tmp_path: Path, steps: int) -> Trainer:
    return Trainer(
        max_steps=steps,
        accelerator="cpu",
        logger=False,
        enable_checkpointing=False,
        enable_progress_bar=False,
        enable_model_summary=False,
        default_root_dir=tmp_path,
        num_sanity_val_steps=0,
    )


def test_non_finite_steps_are_skipped(tmp_path: Path, caplog: pytest.LogCaptureFixture) -> None:
    model = make_model("d", nonfinite_patience=3)
    before = {k: v.clone() for k, v in model.state_dict().items()}
    loader = DataLoader(Batches(3, nan={0, 1}), batch_size=1)
    trainer = _trainer(tmp_path, 2)
    with caplog.at_level("WARNING", logger="undemon.model"):
        trainer.fit(model, train_dataloaders=loader)
    # Two NaN batches: both skipped (weights untouched), a warning naming each batch's samples.
    assert all(torch.equal(before[k], v) for k, v in model.state_dict().items())
    messages = [r.getMessage() for r in caplog.records if "non-finite" in r.getMessage()]
    assert len(messages) == 2 and "sample indices [0]" in messages[0] and "sample indices [1]" in messages[1]
    assert model._nonfinite_in_row == 2


def test_non_finite_streak_aborts_with_a_clear_error(tmp_path: Path) -> None:
    model = make_model("d", nonfinite_patience=2)
    loader = DataLoader(Batches(4, nan={0, 1, 2, 3}), batch_size=1)
    with pytest.raises(NonFiniteLossError, match="2 consecutive steps") as info:
        _trainer(tmp_path, 4).fit(model, train_dataloaders=loader)
    assert "model.nonfinite_patience" in str(info.value)
    assert isinstance(info.value, UndemonError)


def test_a_finite_step_resets_the_streak(tmp_path: Path) -> None:
    model = make_model("d", nonfinite_patience=2)
    # NaN, finite, NaN: never two in a row, so no abort (without the reset it would abort at batch 2).
    loader = DataLoader(Batches(3, nan={0, 2}), batch_size=1)
    _trainer(tmp_path, 3).fit(model, train_dataloaders=loader)
    assert model._nonfinite_in_row == 1


def test_the_non_finite_streak_survives_a_checkpoint(tmp_path: Path) -> None:
    model = make_model("d", nonfinite_patience=3)
    # NaN, NaN: the streak is 2 when the run stops; the resumed run must abort at the next NaN.
    trainer = _trainer(tmp_path, 2)
    trainer.fit(model, train_dataloaders=DataLoader(Batches(2, nan={0, 1}), batch_size=1))
    path = tmp_path / "streak.ckpt"
    trainer.save_checkpoint(path)
    assert torch.load(path, weights_only=True)["undemon_nonfinite_in_row"] == 2
    resumed = make_model("d", nonfinite_patience=3)
    with pytest.raises(NonFiniteLossError, match="3 consecutive steps"):
        _trainer(tmp_path, 4).fit(
            resumed, train_dataloaders=DataLoader(Batches(4, nan={0, 1, 2, 3}), batch_size=1), ckpt_path=path
        )
    # A checkpoint without the key (written before it existed) means no streak.
    fresh = make_model("d")
    fresh._nonfinite_in_row = 5
    fresh.on_load_checkpoint({})
    assert fresh._nonfinite_in_row == 0


def test_checkpoint_loads_with_weights_only(tmp_path: Path) -> None:
    model = make_model("d_dis_p")
    trainer = _trainer(tmp_path, 1)
    trainer.fit(model, train_dataloaders=DataLoader(Batches(2), batch_size=2))
    path = tmp_path / "model.ckpt"
    trainer.save_checkpoint(path)
    ckpt = torch.load(path, weights_only=True)
    hp = ckpt["hyper_parameters"]
    assert type(hp) is dict and (hp["height"], hp["width"], hp["num_frames"]) == (H, W, 3)
    assert set(hp["camera"]) >= {"fx", "fy", "cx", "cy", "baseline"}
    assert hp["model"]["nets"] == NETS["d_dis_p"]
    assert ckpt["lr_schedulers"] and ckpt["optimizer_states"]
    restored = UnDEMoN.load_from_checkpoint(path, weights_only=True)
    assert restored.cfg == model.cfg
    for (k, a), (_, b) in zip(model.state_dict().items(), restored.state_dict().items(), strict=True):
        assert torch.equal(a, b), k
    assert math.isclose(restored.camera.baseline, model.camera.baseline)


def _loss_and_grads(model: UnDEMoN, batch: dict) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
    total, _ = model.compute_losses(batch)
    total.backward()
    grads = {n: p.grad.clone() for n, p in model.named_parameters() if p.grad is not None}
    model.zero_grad()
    return total.detach(), grads


def _same_weights(reference: UnDEMoN, other: UnDEMoN) -> None:
    other.load_state_dict(reference.state_dict())


@pytest.mark.parametrize("speed", [{"channels_last": True}], ids=["channels_last"])
def test_speed_options_keep_loss_and_gradients(speed: dict) -> None:
    from undemon.config import SpeedConfig

    torch.manual_seed(0)
    reference = make_model()
    fast = make_model(speed=SpeedConfig(**speed))
    _same_weights(reference, fast)
    batch = make_batch()
    loss_ref, grads_ref = _loss_and_grads(reference, batch)
    loss_fast, grads_fast = _loss_and_grads(fast, batch)
    torch.testing.assert_close(loss_fast, loss_ref, rtol=1e-5, atol=1e-6)
    assert grads_fast.keys() == grads_ref.keys()
    for name, grad in grads_ref.items():
        # Another summation order over B·H·W terms that cancel: entries agree to a fraction of the
        # tensor's largest (measured: at most 0.72 % with the He-initialised nets), not elementwise.
        scale = float(grad.abs().max())
        torch.testing.assert_close(grads_fast[name], grad, rtol=1e-3, atol=0.02 * scale + 1e-9, msg=name)
    # The layout change is real (and survives a checkpoint round trip through the same state dict).
    conv = next(m for m in fast.dispnet.modules() if isinstance(m, torch.nn.Conv2d))
    assert conv.weight.is_contiguous(memory_format=torch.channels_last)


def test_fused_adam_takes_the_same_step() -> None:
    torch.manual_seed(0)
    models = [make_model(optim=OptimConfig(lr=1e-3, total_steps=10, fused=f)) for f in (None, True)]
    _same_weights(models[0], models[1])
    batch = make_batch()
    for model in models:
        optimizer = model.configure_optimizers()["optimizer"]
        total, _ = model.compute_losses(batch)
        total.backward()
        optimizer.step()
    assert models[1].configure_optimizers()["optimizer"].defaults["fused"] is True
    for (name, a), (_, b) in zip(models[0].named_parameters(), models[1].named_parameters(), strict=True):
        torch.testing.assert_close(b, a, rtol=1e-5, atol=1e-7, msg=name)


@pytest.mark.slow
def test_compiled_losses_match_eager() -> None:
    """``speed.compile_losses`` (torch.compile with dynamic shapes) gives the eager loss and gradients."""
    from undemon.config import SpeedConfig

    torch.manual_seed(0)
    reference = make_model()
    compiled = make_model(speed=SpeedConfig(compile_losses=True))
    _same_weights(reference, compiled)
    for seed, b in ((0, 2), (1, 3)):  # a second batch size reuses the dynamic graph
        batch = make_batch(b=b, seed=seed)
        loss_ref, grads_ref = _loss_and_grads(reference, batch)
        loss_c, grads_c = _loss_and_grads(compiled, batch)
        torch.testing.assert_close(loss_c, loss_ref, rtol=1e-5, atol=1e-6)
        for name, grad in grads_ref.items():
            torch.testing.assert_close(grads_c[name], grad, rtol=1e-3, atol=1e-6, msg=name)


def test_post_processed_validation_uses_the_flip_averaged_disparity(monkeypatch: pytest.MonkeyPatch) -> None:
    """``eval.post_process`` feeds eval.py's post-processing of (disp, disp of the flipped image)."""
    from undemon.config import DepthProtocolConfig
    from undemon.inference import disparity_to_depth_at_gt, post_process_disparity

    torch.manual_seed(0)
    protocol = DepthProtocolConfig(crop="none", post_process=True)
    cfg = model_config("d", init_disp=0.03)
    model = UnDEMoN(cfg, height=H, width=W, num_frames=3, protocol=protocol).eval()
    monkeypatch.setattr(model, "log_dict", lambda *a, **k: None)
    batch = make_batch(b=2)
    gt = torch.rand(2, H, W) * 20 + 5
    batch.update(gt_depth=list(gt), gt_focal=torch.full((2,), 0.58 * W))
    with torch.no_grad():
        model._eval_step(batch, "val")
        disp = model.dispnet(batch["left"])[0][:, 0]
        flipped = model.dispnet(batch["left"].flip(-1))[0][:, 0]
    got = model.val_depth.compute()["abs_rel"]
    pp = post_process_disparity(disp, flipped)
    assert not torch.allclose(pp, disp)  # the check below can tell the two apart
    expected = model.test_depth
    expected.update([disparity_to_depth_at_gt(pp[i], (H, W), 0.58 * W, 0.54) for i in range(2)], list(gt))
    torch.testing.assert_close(got, expected.compute()["abs_rel"])


def test_out_of_view_mask_leaves_the_left_strip_out_of_l1ap() -> None:
    """With ``loss.mask_out_of_view`` the left strip of the left view (no match in the right image)
    no longer counts: corrupting it changes L1ap without the mask and not with it."""
    torch.manual_seed(0)
    losses = {}
    for masked in (False, True):
        model = make_model("d", f"model.loss.terms.L1ap.mask_out_of_view={masked}")
        _constant_disparity(model, 0.125)  # 8 of the 64 columns
        batch = make_batch(b=1)
        clean = model.compute_losses(batch)[1]["L1ap"]
        batch["left"][..., :6] = (
            1.0 - batch["left"][..., :6]
        )  # inside the unmatched strip (with SSIM's margin)
        losses[masked] = (clean, model.compute_losses(batch)[1]["L1ap"])
    assert not torch.allclose(*losses[False])
    torch.testing.assert_close(*losses[True])


def test_validation_on_odometry_batches_logs_the_snippet_pose_errors(monkeypatch: pytest.MonkeyPatch) -> None:
    """A batch with ``gt_poses`` (odometry data, no depth GT) gives val/ate_*, val/re, no depth metrics;
    exact PoseNet outputs give zero error, perturbed ones do not."""
    from undemon.geometry import mat_to_pose_vec, pose_vec_to_mat

    torch.manual_seed(0)
    model = make_model().eval()
    logged: dict[str, torch.Tensor] = {}
    monkeypatch.setattr(model, "log_dict", lambda values, **kwargs: logged.update(values))
    batch = make_batch(b=3)
    true_vecs = 0.05 * torch.randn(3, 2, 6)  # T_{t→t-1}, T_{t→t+1}: source_offsets(3) order
    batch["gt_poses"] = pose_vec_to_mat(true_vecs.reshape(6, 6)).reshape(3, 2, 4, 4)

    for predicted, exact in ((true_vecs, True), (true_vecs + 0.02, False)):
        monkeypatch.setattr(model.posenet, "forward", lambda x, p=predicted: p.clone())
        logged.clear()
        with torch.no_grad():
            model._eval_step(batch, "val")
        model.on_validation_epoch_end()
        assert "val/abs_rel" not in logged and "val/recon_bis" in logged
        errors = [float(logged[f"val/{k}"]) for k in ("ate_aligned", "ate_metric", "re")]
        if exact:
            assert max(errors) < 1e-6
        else:
            assert min(errors) > 1e-4
    # The round trip the test relies on.
    torch.testing.assert_close(mat_to_pose_vec(batch["gt_poses"].reshape(6, 4, 4)), true_vecs.reshape(6, 6))


class _RecordingLogger(Logger):
    """Keeps every ``log_metrics`` call as ``(step, metrics)``."""

    def __init__(self) -> None:
        super().__init__()
        self.calls: list[tuple[int, dict]] = []

    @property
    def name(self) -> str:
        return "recording"

    @property
    def version(self) -> int:
        return 0

    def log_hyperparams(self, params, *args, **kwargs) -> None:  # type: ignore[no-untyped-def]
        pass

    def log_metrics(self, metrics: dict, step: int | None = None) -> None:
        self.calls.append((int(step or 0), dict(metrics)))


def test_disparity_gradients_are_logged_on_the_logged_steps(tmp_path: Path) -> None:
    logger = _RecordingLogger()
    trainer = Trainer(
        max_steps=4,
        accelerator="cpu",
        logger=logger,
        log_every_n_steps=2,
        callbacks=[DisparityGradients(("L1ap", "L2ap"))],
        enable_checkpointing=False,
        enable_progress_bar=False,
        enable_model_summary=False,
        default_root_dir=tmp_path,
        num_sanity_val_steps=0,
    )
    trainer.fit(make_model("d_dis"), train_dataloaders=DataLoader(Batches(4), batch_size=1))
    logged = [(step, m) for step, m in logger.calls if "grad/cos_L1ap_L2ap" in m]
    # Steps 2 and 4 (logger steps 1, 3): the callback measures exactly the steps the logger writes.
    assert [step for step, _ in logged] == [1, 3]
    for _, m in logged:
        assert -1.0 <= m["grad/cos_L1ap_L2ap"] <= 1.0
        assert m["grad/L1ap_rms"] > 0 and m["grad/L2ap_rms"] > 0


def test_term_gradients_name_a_missing_term() -> None:
    with pytest.raises(KeyError, match="L2ap"):
        term_gradients(make_model("d"), make_batch(), ("L1ap", "L2ap"))
