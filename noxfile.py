"""nox sessions: tests, slow tests, lint, typecheck, benchmarks, the stored notebook.

Sessions reuse their virtualenv and install the CPU torch wheel before the project, so no CUDA build
of torch is pulled in.
"""

import nox

nox.options.sessions = ["lint", "typecheck", "tests"]
nox.options.reuse_existing_virtualenvs = True

TORCH = "torch==2.13.0"


def _install(session: nox.Session) -> None:
    session.install(TORCH)
    # As CI (.ci/run): the slurm and video extras, so the SLURM launcher and PyAV tests run.
    session.install("-e", ".[dev,slurm,video]")


@nox.session
def tests(session: nox.Session) -> None:
    _install(session)
    session.run("pytest", "-m", "not slow", *session.posargs)


@nox.session
def tests_slow(session: nox.Session) -> None:
    _install(session)
    session.run("pytest", "-m", "slow", *session.posargs)


@nox.session
def lint(session: nox.Session) -> None:
    session.install("ruff")
    session.run("ruff", "check", ".")
    session.run("ruff", "format", "--check", ".")


@nox.session
def typecheck(session: nox.Session) -> None:
    _install(session)
    session.run("mypy")


@nox.session
def notebook(session: nox.Session) -> None:
    """Re-execute notebooks/results.ipynb and store it with its outputs."""
    _install(session)
    session.run("python", "notebooks/execute.py")


@nox.session
def bench(session: nox.Session) -> None:
    _install(session)
    session.run("python", "benchmarks/run_all.py", *session.posargs)
