"""``masslift bench mass-size``: procedural mass given size against ShapeNetSem's annotations.

Per object the size is its bounding box: ``V = x y z`` (m^3, from ``dims_m``; for ShapeNetSem
from ``aligned.dims``, centimetres, see ``assets/shapenetsem.py``) and the *effective density*
``rho = mass / V`` (kg/m^3), the mass given size that a bbox-density prior reads. Per mapped
category (:data:`MAPPING`) and source (the annotations, each library): n, the median and the
10th/90th percentiles of rho; and per library, the share of real objects whose rho falls below
the library's 5th or above its 95th percentile, and ``ln(median rho_real / median rho_proc)``.
Percentiles are numpy's linear interpolation.

A metadata row counts for a procedural category when one of its category tokens is mapped
there and none of :data:`EXCLUDED`'s; a row that matches several categories goes to the one
of its first category (``category_of``), or is dropped as ambiguous. Mapped rows are then
dropped, each under its first failing reason, for a missing or bad weight, missing or bad dims,
or a largest side above :data:`MAX_SIDE_M` (not a graspable household object).
"""

from __future__ import annotations

import math
import time
from collections import Counter
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from masslift.assets.object_asset import load_library
from masslift.assets.shapenetsem import (
    RowError,
    category_of,
    parse_vector,
    positive_number,
    read_metadata,
)
from masslift.benchmarks.report import markdown_table, write_report

# Procedural category -> the ShapeNetSem category tokens of the same kind of object (only
# those with weighted rows). Bowls include bowls of fruit or cereal: the generator fills a
# quarter of its bowls with rice, cereal or water. Not mapped: fruit (ShapeNetSem's FoodItem
# rows are bowls and plates of food), jug (its one Kettle row is 14 m tall).
MAPPING: dict[str, tuple[str, ...]] = {
    "bottle": ("Bottle", "WineBottle", "BeerBottle", "DrinkBottle"),
    "bowl": ("Bowl", "FruitBowl"),
    "book": ("Book",),
    "candle": ("Candle",),
    "plate": ("Plate",),
    "vase": ("Vase",),
}
# Tokens that rule a row out of a category: procedural plates are never loaded with food.
EXCLUDED: dict[str, tuple[str, ...]] = {"plate": ("FoodItem", "FoodPlate")}
MAX_SIDE_M = 0.6
REAL = "shapenetsem"


@dataclass(frozen=True)
class SizedObject:
    """One object's category, mass and bounding box (metres)."""

    id: str
    category: str
    mass_kg: float
    dims_m: tuple[float, float, float]

    @property
    def box_volume_m3(self) -> float:
        return math.prod(self.dims_m)

    @property
    def density_kg_m3(self) -> float:
        """Effective density: mass over bounding-box volume."""
        return self.mass_kg / self.box_volume_m3


def mapped_category(row: Mapping[str, str]) -> str | None:
    """The procedural category of a metadata row, None when unmapped or excluded; ValueError
    when it matches several and its first category does not decide."""
    tokens = {t.strip() for t in (row.get("category") or "").split(",") if t.strip()}
    hits = [
        c
        for c, names in MAPPING.items()
        if tokens & set(names) and not tokens & set(EXCLUDED.get(c, ()))
    ]
    if len(hits) > 1:
        primary = category_of({"category": row.get("category") or ""})
        first = [c for c in hits if primary in MAPPING[c]]
        if len(first) != 1:
            raise ValueError(f"category {row.get('category')!r} matches {hits}")
        hits = first
    return hits[0] if hits else None


def read_annotations(
    metadata: Path, max_side_m: float = MAX_SIDE_M
) -> tuple[list[SizedObject], dict[str, dict[str, int]]]:
    """The usable mapped rows of a ShapeNetSem metadata CSV, and per category the count of
    mapped rows (``matched``), of those kept and of those dropped per reason."""
    objects: list[SizedObject] = []
    counts: dict[str, Counter[str]] = {c: Counter() for c in MAPPING}
    ambiguous = 0
    for row in read_metadata(metadata):
        try:
            category = mapped_category(row)
        except ValueError:
            ambiguous += 1
            continue
        if category is None:
            continue
        count = counts[category]
        count["matched"] += 1
        try:
            mass = positive_number(row.get("weight") or "", "weight")
            dims_text = (row.get("aligned.dims") or "").strip()
            if not dims_text:
                raise RowError("no dims", "aligned.dims is empty")
            cm = parse_vector(dims_text, "dims")
            if min(cm) <= 0:
                raise RowError("dims not positive", "a side <= 0")
        except RowError as e:
            count[e.reason] += 1
            continue
        dims = (cm[0] / 100.0, cm[2] / 100.0, cm[1] / 100.0)  # (right, up, depth) cm -> our m
        if max(dims) > max_side_m:
            count[f"largest side > {max_side_m:g} m"] += 1
            continue
        count["kept"] += 1
        objects.append(SizedObject(row.get("fullId", "?"), category, mass, dims))
    report = {c: dict(sorted(n.items())) for c, n in counts.items()}
    report["ambiguous"] = {"dropped": ambiguous}
    return objects, report


def read_library(folder: Path) -> list[SizedObject]:
    """Every object of a library folder (``<id>/object.json``)."""
    return [SizedObject(a.id, a.category, a.mass_kg, a.dims_m) for a in load_library(folder)]


def density_stats(objects: Sequence[SizedObject]) -> dict[str, Any]:
    """n, median, 10th and 90th percentile of the effective density and the median box volume
    in litres (None when n is 0)."""
    rho = np.array([o.density_kg_m3 for o in objects])
    if not len(rho):
        return {"n": 0, "median": None, "p10": None, "p90": None, "box_l_median": None}
    p10, median, p90 = np.percentile(rho, [10, 50, 90])
    box_l = 1000.0 * np.median([o.box_volume_m3 for o in objects])
    return {"n": len(rho), "median": median, "p10": p10, "p90": p90, "box_l_median": box_l}


def compare(real: Sequence[SizedObject], proc: Sequence[SizedObject]) -> dict[str, Any] | None:
    """The procedural 5-95% range of rho, the shares of real objects below and above it,
    ``ln(median rho_real / median rho_proc)``, and the share of real objects whose box volume
    lies inside the procedural 5-95% range of box volume (rho falls with size for a hollow or
    shelled object, so the comparison holds where the sizes overlap); None when either side is
    empty."""
    if not real or not proc:
        return None
    rho_real = np.array([o.density_kg_m3 for o in real])
    rho_proc = np.array([o.density_kg_m3 for o in proc])
    p5, p95 = np.percentile(rho_proc, [5, 95])
    v_real = np.array([o.box_volume_m3 for o in real])
    v5, v95 = np.percentile([o.box_volume_m3 for o in proc], [5, 95])
    return {
        "proc_p5": p5,
        "proc_p95": p95,
        "real_below": float(np.mean(rho_real < p5)),
        "real_above": float(np.mean(rho_real > p95)),
        "ln_ratio_median": float(np.log(np.median(rho_real) / np.median(rho_proc))),
        "real_box_inside": float(np.mean((v_real >= v5) & (v_real <= v95))),
    }


def library_labels(folders: Sequence[Path]) -> list[str]:
    """Each library's folder name; the paths as given when two names clash."""
    names = [Path(f).name for f in folders]
    return names if len(set(names)) == len(names) else [str(f) for f in folders]


def run_mass_size(
    objects: Sequence[Path],
    metadata: Path,
    out: Path,
    command: Sequence[str] | None = None,
    max_side_m: float = MAX_SIDE_M,
) -> dict[str, Any]:
    """Compare the libraries with the annotations; write ``mass_size.json``, ``mass_size.md``
    and ``mass_size.png`` under ``out``. Returns ``{"results", "markdown"}``."""
    t0 = time.perf_counter()
    if not objects:
        raise ValueError("bench mass-size: give at least one library with --objects")
    real, annotation_counts = read_annotations(Path(metadata), max_side_m)
    labels = library_labels(objects)
    libraries = dict(zip(labels, (read_library(Path(f)) for f in objects), strict=True))
    categories: dict[str, Any] = {}
    for c in MAPPING:
        real_c = [o for o in real if o.category == c]
        per_lib = {}
        for label, objs in libraries.items():
            proc_c = [o for o in objs if o.category == c]
            per_lib[label] = density_stats(proc_c) | {"vs_real": compare(real_c, proc_c)}
        categories[c] = {REAL: density_stats(real_c), "libraries": per_lib}
    unmapped = {
        label: dict(sorted(Counter(o.category for o in objs if o.category not in MAPPING).items()))
        for label, objs in libraries.items()
    }
    results = {
        "categories": categories,
        "annotations": annotation_counts,
        "unmapped_procedural": unmapped,
        "points": {
            source: [
                {"id": o.id, "category": o.category, "mass_kg": o.mass_kg, "dims_m": o.dims_m}
                for o in objs
                if o.category in MAPPING
            ]
            for source, objs in {REAL: real, **libraries}.items()
        },
    }
    _plot(out / "mass_size.png", real, libraries)
    markdown = _markdown(categories, annotation_counts, unmapped, max_side_m)
    settings = {
        "objects": [str(f) for f in objects],
        "metadata": str(metadata),
        "max_side_m": max_side_m,
        "mapping": MAPPING,
        "excluded": EXCLUDED,
    }
    write_report(
        out,
        "mass_size",
        settings=settings,
        results=results,
        markdown=markdown,
        wall_s=time.perf_counter() - t0,
        command=command,
    )
    return {"results": results, "markdown": markdown}


def _markdown(
    categories: Mapping[str, Any],
    counts: Mapping[str, Mapping[str, int]],
    unmapped: Mapping[str, Mapping[str, int]],
    max_side_m: float,
) -> str:
    header = ["category", "source", "n", "box L median", "rho median", "rho p10", "rho p90"]
    header += ["real < proc p5", "real > proc p95", "ln(real/proc) median", "real box in proc"]
    rows: list[list[Any]] = []
    keys = ("n", "box_l_median", "median", "p10", "p90")
    for c, entry in categories.items():
        rows.append([c, REAL, *(entry[REAL][k] for k in keys), None, None, None, None])
        for label, s in entry["libraries"].items():
            if not s["n"]:
                continue
            v = s["vs_real"] or {}
            shares = ("real_below", "real_above", "ln_ratio_median", "real_box_inside")
            rows.append(["", label, *(s[k] for k in keys), *(v.get(k) for k in shares)])
    drops = []
    for c, n in counts.items():
        if c == "ambiguous":
            continue
        reasons = ", ".join(f"{r} {k}" for r, k in n.items() if r not in ("matched", "kept"))
        drops.append(
            f"{c} ({'/'.join(MAPPING[c])}): {n.get('matched', 0)} rows, {n.get('kept', 0)} kept"
            + (f"; dropped: {reasons}" if reasons else "")
        )
    lines = [
        "### Mass given size: procedural libraries against ShapeNetSem annotations\n",
        "rho: effective density, mass / bounding-box volume (kg/m^3). The shares are of the "
        "real objects outside the library's 5-95% range of rho, and (last column) inside its "
        "5-95% range of box volume.\n",
        markdown_table(header, rows),
        f"Annotated rows per mapped category (dropped: bad weight or dims, largest side > "
        f"{max_side_m:g} m):\n",
        *[f"- {d}" for d in drops],
        f"- matching several categories, undecided: {counts['ambiguous']['dropped']}",
        "",
        "Unmapped procedural categories: "
        + "; ".join(
            f"{label}: " + (", ".join(f"{c} ({n})" for c, n in cats.items()) or "none")
            for label, cats in unmapped.items()
        )
        + ".\n",
        "Plot: mass_size.png (ln box volume against ln mass per category).\n",
    ]
    return "\n".join(lines)


def _plot(
    path: Path, real: Sequence[SizedObject], libraries: Mapping[str, Sequence[SizedObject]]
) -> None:
    from matplotlib.figure import Figure

    from masslift.fileio import save_figure

    def xy(objs: Sequence[SizedObject], c: str) -> tuple[list[float], list[float]]:
        chosen = [o for o in objs if o.category == c]
        return [math.log(o.box_volume_m3) for o in chosen], [math.log(o.mass_kg) for o in chosen]

    cols = 3
    rows = math.ceil(len(MAPPING) / cols)
    fig = Figure(figsize=(3.6 * cols, 3.2 * rows), layout="constrained")
    axes = fig.subplots(rows, cols, squeeze=False).ravel()
    colours = ["tab:blue", "tab:green", "tab:purple", "tab:orange", "tab:brown"]
    for ax, c in zip(axes, MAPPING, strict=False):
        for i, (label, objs) in enumerate(libraries.items()):
            x, y = xy(objs, c)
            if x:
                ax.scatter(x, y, s=10, alpha=0.6, color=colours[i % len(colours)], label=label)
        x, y = xy(real, c)
        ax.scatter(x, y, s=12, alpha=0.7, color="tab:red", marker="x", label=f"{REAL} (real)")
        ax.set_title(f"{c} (real n={len(x)})", fontsize=9)
        ax.set_xlabel("ln box volume (m^3)")
        ax.set_ylabel("ln mass (kg)")
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=7)
    for ax in axes[len(MAPPING) :]:
        ax.set_visible(False)
    fig.suptitle("Mass given size: procedural vs ShapeNetSem", fontsize=10)
    save_figure(fig, path)
