"""Every preset as a real Gymnasium env, its compiled values, registration and portability."""

from __future__ import annotations

import json
import subprocess
import sys

import gymnasium
import mujoco
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import dynshift
from dynshift import BASE_ENVS, PRESETS, DynshiftError, ShiftSpec, build_env, make_env
from tests.helpers import stock_model


def raw_model(name: str) -> mujoco.MjModel:
    preset = PRESETS[name]
    return build_env(BASE_ENVS[preset.env], preset.shift).unwrapped.model


stock = stock_model


@pytest.mark.parametrize("name", sorted(PRESETS))
def test_every_preset_builds_and_passes_check_env(name: str) -> None:
    env = gymnasium.make(PRESETS[name].gym_id)
    check_env(env.unwrapped, skip_render_check=True)
    obs, _ = env.reset(seed=0)
    assert env.observation_space.contains(obs)
    env.close()


def test_paper_shifts_compile_to_the_paper_values() -> None:
    hopper, walker, cheetah = stock("hopper"), stock("walker2d"), stock("halfcheetah")
    assert raw_model("hopper-mass").body("foot").mass[0] == pytest.approx(
        0.5 * hopper.body("foot").mass[0]
    )
    assert raw_model("hopper-morph").geom("torso_geom").size[0] == pytest.approx(0.125)
    np.testing.assert_allclose(
        raw_model("walker2d-broken").joint("foot_joint").range, np.radians([-0.45, 0.45])
    )
    np.testing.assert_allclose(
        raw_model("walker2d-mass").body("foot_left").mass, 0.5 * walker.body("foot_left").mass
    )
    np.testing.assert_allclose(
        raw_model("halfcheetah-broken").joint("bthigh").range, 0.01 * cheetah.joint("bthigh").range
    )
    np.testing.assert_allclose(
        raw_model("halfcheetah-mass").body("bfoot").mass, 0.5 * cheetah.body("bfoot").mass
    )
    np.testing.assert_allclose(
        raw_model("hopper-broken").joint("thigh_joint").range, np.radians([-0.15, 0])
    )
    np.testing.assert_allclose(
        raw_model("hopper-broken").joint("foot_joint").range, np.radians([-18, 18])
    )


def _world_segment(model: mujoco.MjModel, data: mujoco.MjData, geom: str) -> np.ndarray:
    i = model.geom(geom).id
    axis = data.geom_xmat[i].reshape(3, 3)[:, 2] * model.geom_size[i][1]
    return np.sort(np.stack([data.geom_xpos[i] - axis, data.geom_xpos[i] + axis]), axis=0)


def test_walker2d_morph_matches_the_papers_global_coordinates() -> None:
    """The paper lists the edit in Walker2d-v2's world frame; v5 is local, so compare there."""
    model = raw_model("walker2d-morph")
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    expected = {"thigh_geom": (1.05, 1.045), "leg_geom": (1.045, 0.3)}
    for geom, (top, bottom) in expected.items():
        segment = _world_segment(model, data, geom)
        np.testing.assert_allclose(segment[:, [0, 2]], [[0, bottom], [0, top]], atol=1e-9)
    np.testing.assert_allclose(
        _world_segment(model, data, "foot_geom")[:, [0, 2]], [[0, 0.3], [0.2, 0.3]], atol=1e-9
    )
    np.testing.assert_allclose(data.xanchor[model.joint("leg_joint").id], [0, 0, 1.045])
    np.testing.assert_allclose(data.xanchor[model.joint("foot_joint").id], [0, 0, 0.3])


def test_action_noise_perturbs_execution_not_the_recorded_action() -> None:
    clean = build_env(BASE_ENVS["hopper"], ShiftSpec())
    noisy = make_env("hopper-joint-noise")
    clean.reset(seed=3)
    noisy.reset(seed=3)
    action = np.array([0.1, -0.2, 0.3])
    sent = action.copy()
    obs_noisy = noisy.step(sent)[0]
    obs_clean = clean.step(action)[0]
    np.testing.assert_array_equal(sent, action)
    assert not np.allclose(obs_noisy, obs_clean)
    executed = noisy.unwrapped.data.ctrl
    assert np.allclose(executed[:2], action[:2]) and abs(executed[2] - action[2]) <= 0.05


def test_seeded_noise_is_reproducible() -> None:
    runs = []
    for _ in range(2):
        env = make_env("walker2d-joint-noise")
        env.reset(seed=11)
        runs.append([env.step(np.zeros(6))[0] for _ in range(5)])
    np.testing.assert_array_equal(np.array(runs[0]), np.array(runs[1]))


def test_make_env_accepts_presets_and_specs() -> None:
    env = make_env("hopper", shift="mass:foot=0.5x")
    assert env.spec.id == "dynshift/Hopper-v0"
    assert env.spec.kwargs == {"base_env": "hopper", "shift": "mass:foot=0.5x"}
    assert make_env("Hopper-v5").unwrapped.model.body("foot").mass[0] == pytest.approx(
        stock("hopper").body("foot").mass[0]
    )
    with pytest.raises(DynshiftError, match="valid envs: halfcheetah, hopper, walker2d"):
        make_env("ant")
    with pytest.raises(DynshiftError, match="unknown preset 'hopper-nope'; valid presets:"):
        make_env("hopper-nope")


def test_registered_ids_and_spec_kwargs_are_portable() -> None:
    env = gymnasium.make("dynshift/Hopper-morph-v0")
    spec = json.loads(env.spec.to_json())
    assert spec["kwargs"] == {"base_env": "hopper", "shift": "geom-size:torso_geom=0.125"}
    assert "/" not in json.dumps(spec["kwargs"])  # no machine path
    assert env.spec.max_episode_steps == 1000
    assert dynshift.PRESETS["hopper-morph"].gym_id == "dynshift/Hopper-morph-v0"


def test_env_spec_rebuilds_in_a_fresh_process(tmp_path) -> None:
    """As on another machine: new process, empty XML cache, only the spec's JSON."""
    spec_json = gymnasium.make("dynshift/Walker2d-morph-v0").spec.to_json()
    code = (
        "import sys, gymnasium, dynshift\n"
        "env = gymnasium.make(gymnasium.envs.registration.EnvSpec.from_json(sys.argv[1]))\n"
        "print(env.unwrapped.model.body('thigh').mass[0])\n"
    )
    out = subprocess.run(
        [sys.executable, "-c", code, spec_json],
        capture_output=True,
        text=True,
        check=True,
        env={"DYNSHIFT_CACHE": str(tmp_path / "fresh"), "PATH": ""},
    )
    assert float(out.stdout) == pytest.approx(raw_model("walker2d-morph").body("thigh").mass[0])
    assert list((tmp_path / "fresh" / "xml").glob("walker2d-*.xml"))
