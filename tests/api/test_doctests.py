"""The examples in the docstrings of api/ and service/ run (those packages are outside pytest's testpaths)."""

from __future__ import annotations

import doctest
import importlib

import pytest

MODULES = ["api.errors", "api.codec", "api.pointcloud2", "api.schema", "api.client", "api.example_scan", "api.overlay",
           "api.rosbag.tf", "api.rosbag.messages",
           "service.settings"]


@pytest.mark.parametrize("name", MODULES)
def test_docstring_examples(name):
    module = importlib.import_module(name)
    result = doctest.testmod(module, optionflags=doctest.ELLIPSIS | doctest.NORMALIZE_WHITESPACE)
    assert result.failed == 0
