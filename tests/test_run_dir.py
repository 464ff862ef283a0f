"""One directory per run (issue 17): whichever of ``paths.output_dir`` and ``hydra.run.dir`` names it, a
run's checkpoints, metrics and TensorBoard sit beside the config Hydra wrote for it (``.hydra/``), so
``resume=DIR`` composes that run again; ``resume=`` refuses a directory without its config, and a damaged
``last.ckpt`` is replaced by the newest intact checkpoint (or stops the run with one line)."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest
from train_cli import assert_same_weights, finish, run, start, train_cmd

HOW = ("paths.output_dir", "hydra.run.dir")
FIRST_STEPS, RESUMED_STEPS = 2, 4


def _one_line_error(status: int, out: str) -> str:
    assert status == 1, out[-3000:]
    assert "Traceback" not in out, out[-3000:]
    errors = [line for line in out.splitlines() if line.startswith("error: ")]
    assert len(errors) == 1, out[-3000:]
    return errors[0]


def _steps(n: int) -> list[str]:
    return [f"trainer.max_steps={n}", f"trainer.val_check_interval={FIRST_STEPS}"]


@pytest.fixture(scope="module")
def runs(tiny_dataset: Path, tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """A 2-step ``model=d`` run per way of naming its directory, then a copy of each before any resume:
    ``{how: run dir, f"{how} copy": copy}``; the log dir of each is ``<run dir>.parent / "logs"``."""
    base = tmp_path_factory.mktemp("run_dir")
    procs = {}
    for how in HOW:
        run_dir = base / how / "my_run"
        run_dir.parent.mkdir()
        # model=d differs from the default config (d_dis_p): a resume that composed defaults would fail.
        cmd = train_cmd(
            f"data.root={tiny_dataset}", f"paths.log_dir={run_dir.parent / 'logs'}", f"{how}={run_dir}"
        )
        procs[how] = (run_dir, start([*cmd, *_steps(FIRST_STEPS)], run_dir.parent / "first.log"))
    out: dict[str, Path] = {}
    for how, (run_dir, proc) in procs.items():
        status, log = finish(proc, run_dir.parent / "first.log")
        assert status == 0, log[-3000:]
        out[how] = run_dir
        out[f"{how} copy"] = run_dir.parent / "copy"
        shutil.copytree(run_dir, out[f"{how} copy"])
    return out


@pytest.mark.slow
@pytest.mark.parametrize("how", HOW)
def test_outputs_and_config_share_one_directory(runs: dict[str, Path], how: str) -> None:
    run_dir = runs[how]
    assert {p.name for p in (run_dir / ".hydra").iterdir()} == {"config.yaml", "hydra.yaml", "overrides.yaml"}
    assert (run_dir / "checkpoints" / "last.ckpt").is_file() and (run_dir / "metrics.json").is_file()
    assert list((run_dir / "tensorboard").glob("events.out.tfevents.*")) and (run_dir / "train.log").is_file()
    # Nothing went to the default timestamped directory under paths.log_dir.
    assert not (run_dir.parent / "logs").exists()
    # The override that named the directory is recorded there (Hydra keeps its own hydra.* overrides in
    # hydra.yaml, the others in overrides.yaml).
    recorded = "hydra.yaml" if how.startswith("hydra.") else "overrides.yaml"
    assert f"{how}={run_dir}" in (run_dir / ".hydra" / recorded).read_text()


@pytest.mark.slow
def test_resume_composes_the_runs_config_and_survives_a_truncated_last_checkpoint(
    runs: dict[str, Path], tmp_path: Path
) -> None:
    procs = []
    for how in HOW:
        procs.append(
            (
                how,
                runs[how],
                start(
                    train_cmd(f"resume={runs[how]}", *_steps(RESUMED_STEPS), fast=False),
                    tmp_path / f"{how}.log",
                ),
            )
        )
    # A copy whose last.ckpt a dying machine cut short: the run falls back to the best checkpoint, saved
    # at the same step with the same state, and so must end with the very weights of the intact resume.
    damaged = runs["paths.output_dir copy"]
    last = damaged / "checkpoints" / "last.ckpt"
    last.write_bytes(last.read_bytes()[: last.stat().st_size // 3])
    (best,) = [p for p in last.parent.glob("*.ckpt") if p != last]
    cmd = train_cmd(f"resume={damaged}", *_steps(RESUMED_STEPS), fast=False)
    procs.append(("damaged", damaged, start(cmd, tmp_path / "damaged.log")))

    results, outputs = {}, {}
    for name, run_dir, proc in procs:
        status, outputs[name] = finish(proc, tmp_path / f"{name}.log")
        assert status == 0, outputs[name][-3000:]
        results[name] = json.loads((run_dir / "metrics.json").read_text())
        assert not (run_dir.parent / "logs").exists(), name  # still one directory
    for how in HOW:
        # The run's own config (model=d, the tiny world), not the defaults, continued in its directory.
        assert results[how]["model"] == "d" and results[how]["steps"] == RESUMED_STEPS
        assert results[how]["resumed_from"] == str(runs[how] / "checkpoints" / "last.ckpt")
        assert results[how]["run_dir"] == str(runs[how])

    assert results["damaged"]["resumed_from"] == str(best) and results["damaged"]["steps"] == RESUMED_STEPS
    warnings = [
        line
        for line in outputs["damaged"].splitlines()
        if "WARNING" in line and f"cannot resume from {last}" in line
    ]
    assert len(warnings) == 1 and "truncated" in warnings[0], outputs["damaged"][-3000:]
    # Set aside, not deleted: the run's new last.ckpt takes its name (not Lightning's last-v1.ckpt).
    assert (last.parent / "last.ckpt.damaged").is_file() and not (last.parent / "last-v1.ckpt").exists()
    assert f"continuing from {best} instead" in outputs["damaged"]
    assert_same_weights(last, runs["paths.output_dir"] / "checkpoints" / "last.ckpt")


@pytest.mark.slow
def test_no_intact_checkpoint_and_contradicting_directories_stop_with_one_line(
    runs: dict[str, Path], tmp_path: Path
) -> None:
    damaged = runs["hydra.run.dir copy"]
    for ckpt in (damaged / "checkpoints").glob("*.ckpt"):
        ckpt.write_bytes(ckpt.read_bytes()[:1000])
    (damaged / "metrics.json").unlink()
    broken = start(
        train_cmd(f"resume={damaged}", *_steps(RESUMED_STEPS), fast=False), tmp_path / "broken.log"
    )
    a, b = tmp_path / "a", tmp_path / "b"
    both = start(train_cmd(f"paths.output_dir={a}", f"hydra.run.dir={b}"), tmp_path / "both.log")

    error = _one_line_error(*finish(broken, tmp_path / "broken.log"))
    assert error.startswith(f"error: {damaged}/checkpoints/last.ckpt: cannot resume from it: truncated")
    assert f"nor is any other checkpoint in {damaged}/checkpoints" in error
    assert not (damaged / "metrics.json").exists()  # never a silent restart from scratch

    error = _one_line_error(*finish(both, tmp_path / "both.log"))
    assert error.startswith(f"error: config key 'paths.output_dir': {a} differs from hydra.run.dir {b}")
    assert not a.exists()


def test_resume_refuses_a_directory_without_its_config(tmp_path: Path) -> None:
    """The layout of a run that kept .hydra/ elsewhere: checkpoints but no config. Refused before Hydra
    starts, so nothing is written (in particular no .hydra/ of a default config)."""
    run_dir = tmp_path / "run"
    (run_dir / "checkpoints").mkdir(parents=True)
    (run_dir / "checkpoints" / "last.ckpt").write_bytes(b"a checkpoint")
    status, out = run(
        train_cmd(f"resume={run_dir}", f"paths.log_dir={tmp_path / 'logs'}"), tmp_path / "out.log"
    )
    error = _one_line_error(status, out)
    assert error.startswith(f"error: config key 'resume': {run_dir}/.hydra/overrides.yaml not found")
    assert sorted(p.name for p in run_dir.iterdir()) == ["checkpoints"]
    assert not (tmp_path / "logs").exists()
