import math

import pytest

from masslift.assets.object_asset import ObjectAsset


def test_a_record_round_trips_and_bad_sizes_are_refused_by_name(object_assets):
    good = object_assets[0]
    d = good.to_json_dict()
    assert ObjectAsset.from_json_dict(d, root=good.folder) == good
    bad_dims = ([0.1, 0.2], [0.1, 0.2, 0.0], [0.1, -0.2, 0.3], [0.1, math.nan, 0.3],
                [0.1, math.inf, 0.3], [0.1, 0.2, 0.3, 0.4])  # fmt: skip
    for dims in bad_dims:
        with pytest.raises(ValueError, match=r"object\.json: .*dims_m must be 3 positive"):
            ObjectAsset.from_json_dict({**d, "dims_m": dims}, root=good.folder)
    eye = [[1e-3, 0, 0], [0, 1e-3, 0], [0, 0, 1e-3]]
    for inertia in (eye[:2], [[1e-3, 0], [0, 1e-3], [0, 0]], [eye[0], eye[1], [0, 0, math.nan]],
                    [eye[0], eye[1], [0, 0, -math.inf]]):  # fmt: skip
        with pytest.raises(ValueError, match="inertia_kgm2 must be a finite 3x3 matrix"):
            ObjectAsset.from_json_dict({**d, "inertia_kgm2": inertia}, root=good.folder)
