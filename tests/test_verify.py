from __future__ import annotations

import pytest

from dynshift import BASE_ENVS, PRESETS, ShiftSpec
from dynshift.envs.verify import verify_shift


@pytest.mark.parametrize("name", sorted(PRESETS))
def test_every_preset_measurably_changes_the_dynamics(name: str) -> None:
    preset = PRESETS[name]
    result = verify_shift(BASE_ENVS[preset.env], preset.shift, n_states=150)
    assert result.mean_diff > 1e-4, result.summary()
    assert result.max_diff >= result.mean_diff


@pytest.mark.parametrize("env", sorted(BASE_ENVS))
def test_the_empty_shift_measures_zero(env: str) -> None:
    result = verify_shift(BASE_ENVS[env], ShiftSpec(), n_states=150)
    assert result.mean_diff < 1e-12 and result.is_noop  # solver warm-start leaves ~1e-17


def test_the_effect_grows_with_the_head_size() -> None:
    """The paper's Figure 1b sweep: a bigger head is a bigger dynamics gap."""
    sweep = sorted(
        (p for p in PRESETS.values() if p.family == "head-sweep"),
        key=lambda p: p.shift.ops[0].values[0],
    )
    effects = [verify_shift(BASE_ENVS["hopper"], p.shift, n_states=150).mean_diff for p in sweep]
    assert effects == sorted(effects)
