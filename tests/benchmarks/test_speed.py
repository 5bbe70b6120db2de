"""`bench speed` plumbing: probe records, failing probes recorded, report written."""

import json

import pytest

import masslift.benchmarks.speed as speed
from masslift.benchmarks.speed import SpeedBenchConfig, run_speed_bench


def test_train_probe_reads_the_records(monkeypatch):
    import masslift.estimator.bench as estimator_bench

    record = {"variant": "densenet", "image_px": 64, "batch": 16, "samples_per_s": 41.5}
    monkeypatch.setattr(estimator_bench, "bench_train", lambda *a: iter([record]))
    (row,) = speed.probe_train(SpeedBenchConfig(out=None, progress=False))
    assert row["value"] == 41.5 and row["metric"] == "training samples/s (densenet, cpu preset)"
    assert row["note"] == "64 px, batch 16"


def test_failing_probe_is_recorded_and_others_reported(tmp_path, monkeypatch):
    def good(cfg):
        return [speed._row("pkg", "things/s", 12.5, "things/s", "note")]

    def bad(cfg):
        raise RuntimeError("no renderer")

    monkeypatch.setattr(speed, "PROBES", {"good": good, "bad": bad})
    result = run_speed_bench(SpeedBenchConfig(out=tmp_path, progress=False))
    assert result["results"]["failures"] == {"bad": "RuntimeError: no renderer"}
    payload = json.loads((tmp_path / "speed.json").read_text())
    assert payload["results"]["rows"][0]["value"] == 12.5
    assert "cpu" in payload["run"]["machine"]
    md = (tmp_path / "speed.md").read_text()
    assert "| pkg | things/s | 12.5 | things/s | note |" in md and "no renderer" in md

    monkeypatch.setattr(speed, "PROBES", {"bad": bad})
    with pytest.raises(RuntimeError, match="every probe failed"):
        run_speed_bench(SpeedBenchConfig(out=tmp_path / "x", progress=False))
