"""The episode engine: resume, stale and corrupt chunks, and the same records on every executor."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

import masslift.envs.episodes as episodes
from masslift.envs.episodes import EpisodeJob, episode_plan, run_jobs


def _jobs(library: Path, n: int = 5) -> list[EpisodeJob]:
    dirs = tuple(str(p) for p in sorted(library.iterdir()) if (p / "object.json").is_file())
    plan = tuple(episode_plan([Path(d).name for d in dirs], n, seed=1))
    return [
        EpisodeJob("oracle", "oracle", "oracle", plan, dirs, chunk=2),
        EpisodeJob("fixed 20 N", "none", "fixed:20", plan, dirs,
                   {"fixed_grip_force_n": 20.0}, chunk=2),
    ]  # fmt: skip


def test_a_resumed_run_reruns_only_missing_stale_or_corrupt_chunks(library, tmp_path, monkeypatch):
    store = tmp_path / "store"
    first = run_jobs(_jobs(library), store)
    assert [r["episode"] for r in first["oracle"]] == list(range(5))
    assert all("failure_cause" in r for r in first["oracle"])
    files = sorted((store / "oracle").glob("chunk_*.json"))
    assert len(files) == 3  # 2 + 2 + 1 episodes
    files[0].unlink()  # missing
    files[1].write_text('{"fingerprint": "')  # torn by a kill
    stale = json.loads(files[2].read_text()) | {"fingerprint": "0" * 64}
    files[2].write_text(json.dumps(stale))  # written for other settings
    ran = []
    real = episodes._run_chunk
    monkeypatch.setattr(episodes, "_run_chunk", lambda *a: ran.append(a[3]) or real(*a))
    again = run_jobs(_jobs(library), store)
    assert again == first
    assert sorted(len(chunk) for chunk in ran) == [1, 2, 2]  # the three oracle chunks alone


def test_local_pool_and_ray_give_the_records_of_a_serial_run(library):
    serial = run_jobs(_jobs(library, 4))
    assert run_jobs(_jobs(library, 4), workers=2) == serial
    pytest.importorskip("ray")
    assert run_jobs(_jobs(library, 4), workers=2, executor="ray") == serial


def test_jobs_need_distinct_labels_and_a_known_task(library):
    job = _jobs(library)[0]
    with pytest.raises(ValueError, match="share a label"):
        run_jobs([job, job])
    with pytest.raises(ValueError, match="task 'juggle' not in"):
        EpisodeJob("x", "oracle", "oracle", job.plan, job.object_dirs, task="juggle")
