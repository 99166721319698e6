"""``[blocked] replan`` and ``replan_timeout_s``: checked when the config loads, errors named."""

from __future__ import annotations

import pytest

from raptor.errors import ConfigError
from tests.runtime.harness import make_config


def test_the_default_asks_the_planner_service_then_replans_locally(tmp_path) -> None:
    cfg = make_config(tmp_path, tmp_path / "dev")
    assert (cfg.blocked.replan, cfg.blocked.replan_timeout_s) == ("service", 20.0)
    cfg = make_config(tmp_path, tmp_path / "dev", {"blocked": {"replan": "local",
                                                               "replan_timeout_s": 5}})
    assert (cfg.blocked.replan, cfg.blocked.replan_timeout_s) == ("local", 5.0)


@pytest.mark.parametrize(("values", "message"), [
    ({"replan_timeout_s": 0}, "replan_timeout_s must be in (0, 600] s, got 0"),
    ({"replan_timeout_s": 601}, "replan_timeout_s must be in (0, 600] s, got 601"),
    ({"replan_timeout_s": "soon"}, "replan_timeout_s"),
    ({"replan": "laptop"}, "replan must be one of service, local, none, got 'laptop'"),
    ({"replan_timeout": 5}, "replan_timeout: unknown key"),
])
def test_bad_values_are_named_at_load(tmp_path, values, message) -> None:
    with pytest.raises(ConfigError) as info:
        make_config(tmp_path, tmp_path / "dev", {"blocked": values})
    assert "blocked" in str(info.value) and message in str(info.value), str(info.value)
