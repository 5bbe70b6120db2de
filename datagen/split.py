"""The train/test split of an object library: a dataset's own split, or the seeded one."""

from __future__ import annotations

from pathlib import Path

from masslift.core.split import ObjectSplit, mass_spread_log, median_mass_kg, split_objects


def select_objects(
    objects_dir: Path, data: Path | None, seed: int = 0, test_fraction: float = 0.5
) -> ObjectSplit:
    """The split of ``objects_dir``: the split of the dataset ``data`` (the objects an estimator
    trained on it has seen), or without one a seeded object split (``split_objects``)."""
    from masslift.assets.object_asset import load_library

    assets = sorted(load_library(objects_dir), key=lambda a: a.id)
    by_id = {a.id: a for a in assets}
    if data is None:
        if len(assets) < 2:
            raise ValueError(f"{objects_dir}: a train/test split needs at least 2 objects")
        split = split_objects(list(by_id), seed, test_fraction)
        return ObjectSplit.of(
            test=[by_id[i] for i in split["test"]],
            train=[by_id[i] for i in split["train"]],
            source=f"a seeded split of {objects_dir} (seed {seed}, test fraction {test_fraction:g})",
        )
    from masslift.datagen.reader import RGBDDataset

    table = RGBDDataset(data, split="all").objects
    test_ids = set(table.loc[table["split"] == "test", "object_id"])
    train_ids = set(table.loc[table["split"] == "train", "object_id"])
    chosen = [a for a in assets if a.id in test_ids]
    missing = sorted(test_ids - {a.id for a in chosen})
    if missing:
        raise ValueError(
            f"{objects_dir}: {len(missing)} test objects of {data} are not in the library "
            f"(first: {missing[0]}); pass the --objects folder the dataset was rendered from"
        )
    if not chosen:
        raise ValueError(f"{data}: the test split is empty")
    # The constant prior fits the dataset's training masses, as the estimators trained on it.
    train_mass = table.loc[table["split"] == "train", "mass_kg"].to_numpy()
    return ObjectSplit(
        test=chosen,
        train=[a for a in assets if a.id in train_ids],
        constant_kg=median_mass_kg(train_mass),
        source=f"the split of {data}",
        constant_sigma_log=mass_spread_log(train_mass),
    )
