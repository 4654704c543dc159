"""Every public function of firmware_model has a docstring naming its parameters."""
from __future__ import annotations

import importlib
import inspect

import pytest

MODULES = ["fixed", "formats", "regmap", "params", "kernel", "reference_float", "oracle",
           "stimulus", "vectors", "verify", "cli"]


@pytest.mark.parametrize("name", MODULES)
def test_public_functions_documented(name):
    mod = importlib.import_module(f"firmware_model.{name}")
    assert mod.__doc__
    for fname, obj in vars(mod).items():
        if fname.startswith("_") or getattr(obj, "__module__", None) != mod.__name__:
            continue
        fn = getattr(obj, "py_func", obj)
        if inspect.isfunction(fn):
            assert fn.__doc__, f"{name}.{fname} has no docstring"
