"""Benchmark protocols: one frozen definition of the grasp benchmark whose numbers can be quoted.

``masslift bench grasp --protocol v3 --priors ... --out DIR`` builds (or reuses) the protocol's
object libraries under ``DIR/libraries``, checks their content hashes and the pinned versions,
checks that the tasks' env and controller defaults are those the protocol was defined with,
runs ``bench grasp`` on every (library, task) with the protocol's split, episodes and baselines, and reports one headline per prior: the success rate on the test objects
averaged over the libraries and tasks, with a 95% bootstrap interval (episodes resampled within
each run) and the paired gaps to the oracle and to the best fixed force. A report whose
libraries or versions drift from the protocol is still written, but without a headline: it is
an unofficial result. A change to anything the protocol fixes is a new protocol version.
"""

from __future__ import annotations

import hashlib
import importlib.metadata
import math
import platform
from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from types import MappingProxyType
from typing import Any

import numpy as np

from masslift.fileio import derive_seed

BASELINES = ("oracle", "constant", "fixed:best", "none")


@dataclass(frozen=True)
class LibraryDef:
    """A procedural library of the protocol, and the content hash of what it must build to."""

    name: str
    preset: str
    count: int
    seed: int
    sha256: str  # library_sha256 of the built folder


@dataclass(frozen=True)
class ProtocolDef:
    version: str
    libraries: tuple[LibraryDef, ...]
    tasks: tuple[str, ...]
    episodes: int  # per prior and run, over the test objects
    tune_episodes: int  # per fixed-force candidate, over the training objects
    seed: int
    test_fraction: float
    # Versions the figures depend on: physics (mujoco), estimators (torch), the code (masslift).
    pins: Mapping[str, str]
    # task_settings_sha256(): every default of the envs and scripted controllers of the tasks.
    task_settings_sha256: str = ""


_DEFAULT_LIB = LibraryDef(
    "default", "default", 200, 0, "af5dfd0f5147001918ae5f69dd23a575bc418ba38c5eb21a3b61e46277a54dd8"
)
_V1 = ProtocolDef(
    version="v1",
    libraries=(
        _DEFAULT_LIB,
        LibraryDef(
            "hard",
            "hard",
            240,
            0,
            "a9a0e118d9175b935d565b3b5a332aacf6551ef31671b0048a8aec276051b8fc",
        ),
    ),
    tasks=("lift", "carry"),
    episodes=200,
    tune_episodes=100,
    seed=0,
    test_fraction=0.5,
    pins=MappingProxyType(
        {"masslift": "0.1.0", "mujoco": "4.2.0", "torch": "2.14.1", "python": "3.11"}
    ),
    task_settings_sha256="9a65025dd2aa199c6615e63faf097411e9297e84cfd8f8ee1a94ef8c9f71c6c0",
)
# v2: the household library (the hard mix plus soft fruit and full jugs, where no single grip
# force suits every object) replaces hard, and the controller plans its pinch on the object and
# grips for the pinch's torque. v1's figures need the code of commit 2a77f6a.
_V2 = replace(
    _V1,
    version="v2",
    libraries=(
        _DEFAULT_LIB,
        LibraryDef(
            "household",
            "household",
            280,
            0,
            "e7f3aaf74579c180be55cc8d403aa7dd3a83edf5dd173960b8e908df2b4c39cb",
        ),
    ),  # fmt: skip
    task_settings_sha256="25c5a9704d5cc259bafe4c86bcf1cf278dd078abaaebf4c0712b0cb670f0a7ea",
)
# v3: v2's libraries, tasks and settings with every float of the object files rounded to 10
# significant digits, so that they build to the same bytes on every machine. v2's pins are the
# full-precision files of the code before v3, which only some BLAS kernels reproduce.
_V3 = replace(
    _V2,
    version="v3",
    libraries=(
        LibraryDef(
            "default",
            "default",
            200,
            0,
            "b07d51725771632f18ec5506a3646bc1020212f18b0f67eb41a97ca5269ae6b6",
        ),
        LibraryDef(
            "household",
            "household",
            280,
            0,
            "96a64ffef3cbe453b14ab2b8ac3debb735bb010ded3a6691546a044d14372754",
        ),
    ),  # fmt: skip
)
PROTOCOLS: Mapping[str, ProtocolDef] = MappingProxyType({"v1": _V1, "v2": _V2, "v3": _V3})
LATEST = "v3"  # the protocol the current code reproduces


def library_sha256(folder: Path) -> str:
    """Hash of what decides the physics of a library: every object's ``object.json``, its MJCF
    and its collision meshes (visual meshes and textures, which only cameras see, are left out)."""
    import json

    digest = hashlib.sha256()
    for meta in sorted(Path(folder).glob("*/object.json")):
        record = json.loads(meta.read_bytes())
        for name in ("object.json", record["mjcf"], *record["collision_meshes"]):
            path = meta.parent / name
            digest.update(f"{meta.parent.name}/{name}".encode() + b"\0" + path.read_bytes())
    return digest.hexdigest()


# Options added after protocols were defined, with the value that runs the tasks as before:
# left out of the hash at that value (so a new option does not move every protocol), hashed at
# any other. The v1 observation's mass_prior_sigma is not read by the scripted controller at
# grip_z 0, and one prior view is the view the protocols were measured with.
_NEUTRAL_OPTIONS: dict[str, dict[str, Any]] = {
    "env": {
        "prior_views": 1,
        "prior_view_noise": "none",
        "include_prior_sigma": True,
        "grip_action": "linear",
        "wrist_sensor": False,
        "wrist_noise": None,
    },
    "controller": {
        "grip_z": 0.0,
        "touch_follows_grip": True,
        # The re-grip on the wrist's posterior: off, its two step counts then unread.
        "regrip": False,
        "regrip_settle_steps": 5,
        "regrip_pause_steps": 8,
    },
}


def _hashed(part: str, config: Any) -> dict[str, Any]:
    return {k: v for k, v in asdict(config).items() if _NEUTRAL_OPTIONS[part].get(k, ...) != v}


def task_settings_sha256() -> str:
    """Hash of the tasks' settings as the code defines them now: env configurations (time
    limits, randomisation, thresholds) and scripted-controller defaults, lift and carry."""
    import json

    from masslift.envs.carry import CarryConfig
    from masslift.envs.config import LiftConfig
    from masslift.envs.controller import ControllerConfig, carry_controller_config

    settings = {
        task: {"env": _hashed("env", env), "controller": _hashed("controller", controller)}
        for task, env, controller in (
            ("lift", LiftConfig(), ControllerConfig()),
            ("carry", CarryConfig(), carry_controller_config()),
        )
    }
    return hashlib.sha256(json.dumps(settings, sort_keys=True).encode()).hexdigest()


def current_versions() -> dict[str, str]:
    """The versions a protocol pins, as installed (torch read from its metadata, not imported)."""
    import mujoco

    import masslift

    try:
        torch = importlib.metadata.version("torch")
    except importlib.metadata.PackageNotFoundError:
        torch = "not installed"
    return {
        "masslift": masslift.__version__,
        "mujoco": mujoco.__version__,
        "torch": torch,
        "python": platform.python_version(),
    }


def _build_library(lib: LibraryDef, folder: Path, workers: int) -> None:
    """Build (or complete) ``lib`` in ``folder`` with the asset pipeline's resumable builder."""
    from masslift.assets.build import BuildConfig, ProceduralJob, build_library

    jobs = [ProceduralJob(i, lib.seed, None, lib.preset) for i in range(lib.count)]
    build_library(jobs, BuildConfig(out_root=folder, workers=workers, progress=False))


def _prepare(
    proto: ProtocolDef, out: Path, workers: int
) -> tuple[dict[str, str], dict[str, str], list[str]]:
    """Build (or reuse) the protocol's libraries under ``out/libraries``; (their hashes, the
    installed versions, what drifts from the protocol)."""
    hashes = {}
    for lib in proto.libraries:
        folder = out / "libraries" / lib.name
        _build_library(lib, folder, workers)
        hashes[lib.name] = library_sha256(folder)
    versions = current_versions()
    return hashes, versions, drift(proto, hashes, versions)


def _record(proto: ProtocolDef) -> dict[str, Any]:
    """The protocol's definition as plain data, for the reports."""
    return {
        **{k: getattr(proto, k) for k in ("version", "tasks", "episodes", "tune_episodes")},
        **{k: getattr(proto, k) for k in ("seed", "test_fraction")},
        "libraries": [asdict(lib) for lib in proto.libraries],
        "pins": dict(proto.pins),
    }


def drift(proto: ProtocolDef, hashes: Mapping[str, str], versions: Mapping[str, str]) -> list[str]:
    """What differs from the protocol's definition (empty: an official result)."""
    problems = []
    for lib in proto.libraries:
        if hashes[lib.name] != lib.sha256:
            problems.append(
                f"library {lib.name!r} hashes to {hashes[lib.name][:12]}..., the protocol pins "
                f"{lib.sha256[:12]}..."
            )
    if proto.task_settings_sha256 and task_settings_sha256() != proto.task_settings_sha256:
        problems.append(
            "the tasks' env or controller defaults differ from those protocol "
            f"{proto.version} was defined with"
        )
    for name, pinned in proto.pins.items():
        have = versions.get(name, "unknown")
        if not (have == pinned or have.startswith(pinned + ".")):
            problems.append(f"{name} {have} (protocol {proto.version} pins {pinned})")
    return problems


def _success(records: Sequence[dict[str, Any]]) -> dict[int, float]:
    return {r["episode"]: float(r["success"]) for r in records if "error" not in r}


def _stratified(
    runs: Sequence[dict[int, float]], rng: np.random.Generator, n: int = 2000
) -> tuple[float, float, float]:
    """(mean over runs of the run means, 2.5 and 97.5 percentiles over bootstrap resamples of
    the episodes within each run)."""
    values = [np.array(list(r.values())) for r in runs]
    point = float(np.mean([v.mean() for v in values]))
    boot = np.zeros(n)
    for v in values:
        boot += v[rng.integers(0, len(v), (n, len(v)))].mean(axis=1)
    boot /= len(values)
    return point, float(np.percentile(boot, 2.5)), float(np.percentile(boot, 97.5))


def headline(per_run: Sequence[Mapping[str, dict[int, float]]], seed: int) -> dict[str, Any]:
    """Per prior: success averaged over runs, and its paired gaps to the oracle and best fixed."""
    out: dict[str, Any] = {}
    for prior in per_run[0]:
        rng = np.random.default_rng(derive_seed(seed, "protocol", prior))
        point = _stratified([r[prior] for r in per_run], rng)
        row: dict[str, Any] = dict(zip(("success", "lo", "hi"), point, strict=True))
        for ref in ("oracle", "fixed:best"):
            if ref in per_run[0] and ref != prior:
                diffs = [
                    {k: r[prior][k] - r[ref][k] for k in r[prior].keys() & r[ref].keys()}
                    for r in per_run
                ]
                gap = _stratified(diffs, rng)
                row[f"minus_{ref}"] = dict(zip(("diff", "lo", "hi"), gap, strict=True))
        out[prior] = row
    return out


def run_protocol(
    version: str,
    priors: Sequence[str],
    runs: Sequence[Path],
    out: Path,
    workers: int = 2,
    progress: bool = True,
    executor: str = "local",
    ray_address: str | None = None,
) -> dict[str, Any]:
    """Run protocol ``version`` for ``priors`` (the baselines are always included), its
    episodes on ``executor`` (masslift.core.executor)."""
    import time

    from masslift.benchmarks.grasp import GraspBenchConfig, run_grasp_bench
    from masslift.benchmarks.report import markdown_table

    if version not in PROTOCOLS:
        raise ValueError(f"unknown protocol {version!r}; choose from {', '.join(PROTOCOLS)}")
    proto = PROTOCOLS[version]
    t0 = time.perf_counter()
    specs = list(dict.fromkeys([*BASELINES, *priors, *(f"estimator:{r}" for r in runs)]))
    out = Path(out)
    hashes, versions, problems = _prepare(proto, out, workers)
    per_run, tables = [], {}
    for lib in proto.libraries:
        for task in proto.tasks:
            cfg = GraspBenchConfig(
                objects=out / "libraries" / lib.name,
                out=out / f"{lib.name}_{task}",
                priors=tuple(specs),
                episodes=proto.episodes,
                seed=proto.seed,
                task=task,
                test_fraction=proto.test_fraction,
                tune_episodes=proto.tune_episodes,
                workers=workers,
                executor=executor,
                ray_address=ray_address,
                progress=progress,
            )
            result = run_grasp_bench(cfg)
            labels = list(result["results"]["summary"])  # in the order of ``specs``
            per_run.append(
                {s: _success(result["episodes"][lab]) for s, lab in zip(specs, labels, strict=True)}
            )
            tables[f"{lib.name} {task}"] = {
                s: result["results"]["summary"][lab]["success"]["rate"]
                for s, lab in zip(specs, labels, strict=True)
            }
    scores = headline(per_run, proto.seed)
    md = [f"## masslift grasp benchmark, protocol {version}\n\n"]
    if problems:
        md.append(
            "**No headline: this run drifts from protocol "
            f"{version}** ({'; '.join(problems)}). The per-run tables below are an unofficial "
            "result; run without --protocol to label it as one.\n\n"
        )
    else:
        rows = [
            [
                s,
                f"{v['success']:.3f} [{v['lo']:.3f}, {v['hi']:.3f}]",
                _gap(v.get("minus_oracle")),
                _gap(v.get("minus_fixed:best")),
            ]
            for s, v in scores.items()
        ]
        header = ["prior", "headline success", "minus oracle", "minus best fixed force"]
        md.append(markdown_table(header, rows) + "\n\n")
    run_names = list(tables)
    md.append("Success per library and task:\n\n")
    md.append(
        markdown_table(
            ["prior", *run_names],
            [[s, *(f"{tables[r][s]:.2f}" for r in run_names)] for s in specs],
        )
        + "\n"
    )
    md.append(
        f"\nVersions: {', '.join(f'{k} {v}' for k, v in versions.items())}. Library hashes: "
        + ", ".join(f"{k} {v[:12]}" for k, v in hashes.items())
        + ".\n"
    )
    results = _results(proto, problems, versions, hashes, scores) | {"per_run_success": tables}
    return _write(out, "protocol", {"protocol": version, "priors": specs}, results, md, t0)


def _results(
    proto: ProtocolDef,
    problems: list[str],
    versions: Mapping[str, str],
    hashes: Mapping[str, str],
    scores: Mapping[str, Any],
) -> dict[str, Any]:
    """What every protocol report records; the headline only for an official run."""
    return {
        "protocol": _record(proto),
        "official": not problems,
        "drift": problems,
        "versions": versions,
        "library_sha256": hashes,
        "headline": scores if not problems else None,
    }


def _write(
    out: Path,
    name: str,
    settings: dict[str, Any],
    results: dict[str, Any],
    md: list[str],
    t0: float,
) -> dict[str, Any]:
    import time

    from masslift.benchmarks.report import write_report

    markdown = "".join(md)
    write_report(out, name, settings=settings, results=results, markdown=markdown,
                 wall_s=time.perf_counter() - t0)  # fmt: skip
    return {"results": results, "markdown": markdown}


def _gap(g: dict[str, float] | None) -> str:
    if g is None or not all(math.isfinite(g[k]) for k in ("diff", "lo", "hi")):
        return "-"
    return f"{g['diff']:+.3f} [{g['lo']:+.3f}, {g['hi']:+.3f}]"


def run_mass_protocol(
    version: str, runs: Sequence[Path], out: Path, workers: int = 2, progress: bool = True
) -> dict[str, Any]:
    """``bench mass --protocol``: each library rendered from the robot's rig (the tabletop
    scene, the protocol's seed and split, so its test objects are the grasp benchmark's), every
    run and baseline scored on the test views; headline: ALDE and q averaged over libraries."""
    import time

    from masslift.benchmarks.mass import MassBenchConfig, run_mass_bench
    from masslift.benchmarks.report import markdown_table
    from masslift.datagen.generate import DatagenConfig
    from masslift.datagen.run import RunOptions, generate_dataset
    from masslift.datagen.views import TABLE_AZIMUTHS_V1_DEG

    if version not in PROTOCOLS:
        raise ValueError(f"unknown protocol {version!r}; choose from {', '.join(PROTOCOLS)}")
    proto = PROTOCOLS[version]
    t0 = time.perf_counter()
    out = Path(out)
    hashes, versions, problems = _prepare(proto, out, workers)
    # Clean, unrandomised views: what the protocols were defined with (datagen's defaults
    # then), so their figures stay comparable now that training sets default to randomised
    # and noisy views.
    # The same goes for the object's turns: +-30 deg, not the full circle training sets now use.
    config = DatagenConfig(scene="tabletop", seed=proto.seed, test_fraction=proto.test_fraction,
                           noise="none", randomize=None,
                           table_azimuths_deg=TABLE_AZIMUTHS_V1_DEG)  # fmt: skip
    per_library = {}
    for lib in proto.libraries:
        data = out / "data" / lib.name
        generate_dataset(
            out / "libraries" / lib.name,
            data,
            config,
            RunOptions(workers=workers, progress=progress),
        )
        bench = MassBenchConfig(data=data, out=out / f"{lib.name}_mass", runs=tuple(runs),
                                seed=proto.seed, progress=progress)  # fmt: skip
        per_library[lib.name] = run_mass_bench(bench)["results"]["summary"]
    models = list(next(iter(per_library.values())))
    scores = {
        m: {
            "alde": float(np.mean([per_library[lib][m]["alde"] for lib in per_library])),
            "q": float(np.mean([per_library[lib][m]["q"] for lib in per_library])),
        }
        for m in models
    }
    md = [f"## masslift mass benchmark, protocol {version} (robot views)\n\n"]
    if problems:
        md.append(f"**No headline: this run drifts from protocol {version}** "
                  f"({'; '.join(problems)}).\n\n")  # fmt: skip
    else:
        header = ["model", "headline ALDE", "headline q"]
        rows = [[m, f"{v['alde']:.3f}", f"{v['q']:.3f}"] for m, v in scores.items()]
        md.append(markdown_table(header, rows) + "\n\n")
    header = ["model", *(f"{lib} ALDE [95% CI]" for lib in per_library)]
    rows = [
        [
            m,
            *(
                f"{s[m]['alde']:.3f} [{s[m]['alde_lo']:.3f}, {s[m]['alde_hi']:.3f}]"
                for s in per_library.values()
            ),
        ]  # fmt: skip
        for m in models
    ]
    md.append("Per library (test views):\n\n" + markdown_table(header, rows) + "\n")
    md.append(f"\nVersions: {', '.join(f'{k} {v}' for k, v in versions.items())}.\n")
    results = _results(proto, problems, versions, hashes, scores) | {"per_library": per_library}
    settings = {"protocol": version, "runs": [str(r) for r in runs]}
    return _write(out, "protocol_mass", settings, results, md, t0)
