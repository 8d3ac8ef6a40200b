"""bpa.io.json_safe: the one JSON sanitiser of the project."""
from __future__ import annotations

import json

import numpy as np
import pytest

from bpa.io import json_safe


def test_json_safe_writes_strict_json_of_numpy_results():
    report = {
        "distance": np.float64(np.inf), "nan": float("nan"), "count": np.int64(7),
        "ratio": np.float32(0.5), "closed": np.bool_(False), "flag": True, "none": None,
        "matrix": np.array([[1.0, np.nan], [np.inf, -2.0]]), "ids": np.arange(3, dtype=np.int32),
        "nested": ({"r": (np.float64(1.5), -np.inf)}, [np.int8(-1)]), "name": "bunny",
        np.int64(4): "numpy key", 2: "int key", ("a", 1): "tuple key",
    }
    out = json_safe(report)
    assert out == {
        "distance": None, "nan": None, "count": 7, "ratio": 0.5, "closed": False, "flag": True,
        "none": None, "matrix": [[1.0, None], [None, -2.0]], "ids": [0, 1, 2],
        "nested": [{"r": [1.5, None]}, [-1]], "name": "bunny",
        4: "numpy key", 2: "int key", "('a', 1)": "tuple key",
    }
    # bools stay bools (not 0/1), integers stay integers, every value is a plain Python one
    assert type(out["closed"]) is bool and type(out["flag"]) is bool and type(out["count"]) is int
    assert type(out["ratio"]) is float and type(out["ids"][0]) is int
    assert next(k for k in out if k == 4).__class__ is int
    text = json.dumps(out, allow_nan=False)
    assert json.loads(text)["4"] == "numpy key"
    # the input is not modified
    assert np.isnan(report["matrix"][0, 1]) and isinstance(report["nested"], tuple)


def test_json_safe_output_is_what_json_refuses_without_it():
    value = {"d": np.float64(np.inf)}
    with pytest.raises(ValueError, match="Out of range float"):
        json.dumps(value, allow_nan=False)
    assert json.dumps(json_safe(value), allow_nan=False) == '{"d": null}'


def test_json_safe_leaves_other_objects_alone():
    marker = object()
    assert json_safe(marker) is marker
    assert json_safe("text") == "text" and json_safe(3) == 3 and json_safe(2.5) == 2.5
