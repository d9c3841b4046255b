"""Random values for every configuration key end in a valid configuration or a clear
InputError naming the key — never another exception."""

from __future__ import annotations

import math

from hypothesis import given, settings
from hypothesis import strategies as st

from slam.config import load_configs, reference_table
from slam.errors import InputError

KEYS = [k for k, _, _ in reference_table()]

values = st.one_of(
    st.none(),
    st.booleans(),
    st.integers(-10**6, 10**6),
    st.floats(allow_nan=True, allow_infinity=True),
    st.text(max_size=12),
    st.lists(st.integers(-5, 5), max_size=3),
)


def _yaml(v) -> str:
    if v is None:
        return "null"
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        return ".nan" if math.isnan(v) else (".inf" if v > 0 else "-.inf") if math.isinf(v) else repr(v)
    if isinstance(v, str):
        return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
    return repr(v)


@settings(max_examples=300, deadline=None)
@given(st.sampled_from(KEYS), values)
def test_random_value_for_any_key(key, value):
    try:
        run, tools = load_configs(overrides=[f"{key}={_yaml(value)}"])
    except InputError as exc:
        assert key.split(".")[0] in str(exc) or "--set" in str(exc)
        assert "\n" not in str(exc)
        return
    dumped = {**run.model_dump(), **tools.model_dump()}
    for part in key.split("."):
        dumped = dumped[part] if isinstance(dumped, dict) else None
    if isinstance(dumped, float):
        assert math.isfinite(dumped)
