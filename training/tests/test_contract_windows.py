"""Window shapes the contract must accept and refuse: a step may execute up to the horizon's last
action (n_obs - 1 + n_act <= horizon), which is how a short-look-ahead model is built."""
import json
import math

import pytest

from facepolicy.contract.manifest import Contract, ManifestError
from facepolicy.template import SHIPPED_TEMPLATE

DEFAULT = json.loads((SHIPPED_TEMPLATE / "manifest.json").read_text())


def with_windows(horizon: int, n_obs: int, n_act: int, audio_right: int) -> dict:
    m = json.loads(json.dumps(DEFAULT))
    w = m["windows"]
    spf = m["sample_rate"] / m["fps"]
    w.update(horizon=horizon, n_obs=n_obs, n_act=n_act, audio_right=audio_right,
             executed_slice=[n_obs - 1, n_obs - 1 + n_act],
             audio_window=w["audio_left"] + math.ceil(horizon * spf - 1e-9) + audio_right)
    if m["schema_version"] >= 2:  # the stored look-ahead a reader checks against these windows
        w["lookahead_samples"] = w["audio_window"] - w["audio_left"] - math.floor(n_obs * m["sample_rate"] / m["fps"])
    # A closure detector's shapes follow the horizon: left out, this test is about the windows.
    m.pop("closure", None)
    m["graphs"].pop("closure", None)
    return m


def test_a_step_that_executes_up_to_the_horizons_last_action_is_accepted():
    c = Contract.from_manifest(with_windows(horizon=10, n_obs=8, n_act=3, audio_right=1200))
    assert (c.horizon, c.n_obs, c.n_act) == (10, 8, 3)
    assert c.lookahead_samples == 2268  # 141.75 ms: (H - n_obs) frames plus the right margin


def test_windows_past_the_horizon_are_refused():
    with pytest.raises(ManifestError, match="do not fit"):
        Contract.from_manifest(with_windows(horizon=10, n_obs=8, n_act=4, audio_right=1200))
