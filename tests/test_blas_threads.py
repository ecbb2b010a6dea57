"""Every process pool of the experiments pins its workers to one BLAS thread (core.threads), and the
training loop runs numpy on one BLAS thread: setting OPENBLAS_NUM_THREADS inside a forked worker did nothing."""

from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

from core.threads import blas_threads, one_blas_thread, pin_blas_threads

ROOT = Path(__file__).resolve().parents[1]


def test_a_pinned_worker_runs_one_blas_thread():
    with ProcessPoolExecutor(max_workers=1, initializer=pin_blas_threads) as pool:
        assert pool.submit(blas_threads).result(timeout=60) == 1
    with one_blas_thread():
        assert blas_threads() == 1


def test_every_experiment_pool_is_pinned():
    experiments = sorted((ROOT / "emberswarm" / "experiments").glob("*.py"))
    assert len(experiments) > 2
    for path in [*experiments, ROOT / "emberswarm" / "sweep.py"]:  # the experiments' pools are the sweep's
        text = path.read_text()
        pools = text.count("ProcessPoolExecutor(")
        assert text.count("initializer=pin_blas_threads") == pools, path.name
    for path in experiments:  # an environment variable set in a worker comes too late: numpy is loaded
        assert "OPENBLAS_NUM_THREADS" not in path.read_text(), path.name


def test_an_experiment_without_a_pool_runs_one_blas_thread_too(tmp_path, monkeypatch):
    """--workers 1 flies the episodes in the calling process: there, too, BLAS runs one thread."""
    from core.config import load
    from emberswarm.experiments import paper as experiment
    from emberswarm.sweep import Sweep

    seen: list[int] = []
    real = experiment._run_jobs

    def spy(args):
        seen.append(blas_threads())
        return real(args)

    monkeypatch.setattr(experiment, "_run_jobs", spy)
    cfg = load(ROOT / "tests" / "emberswarm" / "tiny_experiment.toml",
               {"world": {"grid": 40, "ticks": 10}, "drones": {"count": 4}})
    experiment.run_paper(cfg, tmp_path, 1, 0, sweep=Sweep(workers=1), progress=False, only_arms=["hg"])
    assert seen and set(seen) == {1}
