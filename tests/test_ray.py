"""``--backend ray`` on a local Ray instance with 2 CPUs: the same results.json as
``--workers``, and a task whose worker dies is run again (``phmcts[ray]``)."""

import os

import pytest

from phmcts.commands.cli import main

ray = pytest.importorskip(
    "ray", reason="the ray extra is not installed: pip install -e '.[test,ray]'")


def _search(root, out, *extra):
    return main(["experiment", "search", "--data-root", str(root), "--scenario",
                 "SYN_Roundabout", "--pairs", "1", "--seeds", "2", "--methods",
                 "ph-mcts/noisy-gt,mcts", "--iterations", "100,300", "--workers", "2",
                 "--out", str(out), *extra])


def test_ray_backend_gives_the_same_results_as_processes(synthetic_dataset, tmp_path):
    assert _search(synthetic_dataset, tmp_path / "proc") == 0
    assert _search(synthetic_dataset, tmp_path / "ray", "--backend", "ray") == 0
    assert ((tmp_path / "ray" / "results.json").read_bytes()
            == (tmp_path / "proc" / "results.json").read_bytes())
    assert not ray.is_initialized()  # the local instance it started is shut down


def test_a_task_whose_worker_dies_is_run_again(tmp_path):
    from phmcts.experiments.ray_backend import run_ray
    marker = tmp_path / "died"

    def job(j):
        if j["k"] == 1 and not marker.exists():
            marker.write_text("x")
            os._exit(1)  # the worker process dies mid-task
        return {"k": j["k"], "square": j["k"] ** 2}

    done = []
    out = run_ray(job, [{"k": k} for k in range(4)], 2, "test",
                  on_done=lambda j, r: done.append(j["k"]))
    assert [r["square"] for r in out] == [0, 1, 4, 9] and sorted(done) == [0, 1, 2, 3]
    assert marker.exists()


def test_address_needs_the_ray_backend(synthetic_dataset, tmp_path, capsys):
    assert _search(synthetic_dataset, tmp_path / "x", "--address", "auto") == 2
    assert "--address needs --backend ray" in capsys.readouterr().err
