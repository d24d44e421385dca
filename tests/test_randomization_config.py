"""Randomization configuration: presets, JSON overrides, refusals, seeding, reset resampling."""

from __future__ import annotations

import json
from dataclasses import fields, replace

import numpy as np
import pytest
from conftest import zeros

from randomization.config import (
    PRESETS,
    RandomizationConfig,
    RandomizationError,
    load_randomization,
    preset_off,
)
from randomization.sample import PARAM_ITEMS, model_fields, resample, sample_params


def test_presets_exist_and_load():
    assert set(PRESETS) == {"wtw", "off", "wide"}
    wtw, off, wide = (load_randomization(n) for n in ("wtw", "off", "wide"))
    assert load_randomization(None) == wtw == RandomizationConfig()
    assert wtw.friction.lo == 0.1 and wtw.friction.hi == 3.0 and wtw.friction.enabled
    assert not wtw.com_offset.enabled and not wtw.push.enabled and not wtw.kp_factor.enabled
    on = [f.name for f in fields(off) if getattr(off, f.name).enabled]
    assert on == ["action_lag"]  # the released fixed 30 ms stays
    assert off.action_lag.lo == off.action_lag.hi == 6
    assert wide.friction.lo < wtw.friction.lo and wide.push.enabled and wide.com_offset.enabled
    assert wide.action_lag.lo == 4 and wide.action_lag.hi == 8


def test_json_overrides_load(tmp_path):
    path = tmp_path / "rand.json"
    path.write_text(
        json.dumps(
            {
                "friction": {"lo": 0.5, "hi": 1.5},
                "push": {"enabled": True, "interval_s": 5.0},
                "action_lag": {"lo": 4, "hi": 8},
            }
        )
    )
    cfg = load_randomization(str(path))
    assert (cfg.friction.lo, cfg.friction.hi, cfg.friction.enabled) == (0.5, 1.5, True)
    assert cfg.push.enabled and cfg.push.interval_s == 5.0 and cfg.push.hi == 0.5
    assert cfg.restitution == RandomizationConfig().restitution  # the rest is 'wtw'
    assert load_randomization(path) == cfg  # a Path works too
    # overrides on another preset
    path.write_text(json.dumps({"preset": "off", "friction": {"enabled": True}}))
    cfg = load_randomization(str(path))
    assert cfg.friction.enabled and not cfg.restitution.enabled


def test_round_trip_through_a_dict():
    for name in PRESETS:
        cfg = load_randomization(name)
        assert RandomizationConfig.from_dict(json.loads(json.dumps(cfg.to_dict()))) == cfg


@pytest.mark.parametrize(
    ("override", "message"),
    [
        ({"friction": {"lo": 0.0}}, "friction must be > 0"),
        ({"friction": {"lo": -0.5}}, "friction must be > 0"),
        ({"added_mass": {"lo": 3.0, "hi": -1.0}}, "lo 3.0 > hi -1.0"),
        ({"restitution": {"hi": 1.0}}, "restitution must lie in"),
        ({"motor_strength": {"lo": 0.0}}, "motor_strength must be > 0"),
        ({"kp_factor": {"enabled": True, "lo": -1.0}}, "kp_factor must be > 0"),
        ({"action_lag": {"lo": 2.5, "hi": 3}}, "whole, non-negative"),
        ({"action_lag": {"lo": -1, "hi": 3}}, "whole, non-negative"),
        ({"friction": {"hi": float("nan")}}, "finite number"),
        ({"friction": {"lo": "low"}}, "finite number"),
        ({"gravity_offset": {"interval_s": 0.0}}, "interval_s > 0"),
        ({"friction": {"resample": "sometimes"}}, "not in"),
        ({"noise_q": {"resample": "env"}}, "not possible"),
        ({"noise_qd": {"lo": 0.5, "hi": 1.5}}, "range around 0"),
        ({"frictoin": {"lo": 0.5}}, "unknown randomization items"),
        ({"friction": {"low": 0.5}}, "friction:"),
        ({"friction": 0.5}, "expected an object"),
    ],
)
def test_nonsense_ranges_are_refused(tmp_path, override, message):
    with pytest.raises(RandomizationError, match=message):
        RandomizationConfig.from_dict(override)
    path = tmp_path / "bad.json"
    path.write_text(json.dumps(override))
    with pytest.raises(RandomizationError, match=message):
        load_randomization(str(path))


def test_negative_base_mass_is_refused(make_env):
    cfg = RandomizationConfig.from_dict({"added_mass": {"lo": -10.0, "hi": 0.0}})
    with pytest.raises(RandomizationError, match=r"base mass .* <= 0"):
        make_env(num_envs=1, rand=cfg)
    cfg.check_mass(20.0)  # fine for a heavier base


def test_files_that_are_not_configs_are_refused(tmp_path):
    with pytest.raises(RandomizationError, match="neither a preset"):
        load_randomization(str(tmp_path / "missing.json"))
    bad = tmp_path / "bad.json"
    bad.write_text("{not json")
    with pytest.raises(RandomizationError, match="not valid JSON"):
        load_randomization(str(bad))
    bad.write_text("[1, 2]")
    with pytest.raises(RandomizationError, match="JSON object"):
        load_randomization(str(bad))
    bad.write_text(json.dumps({"preset": "extreme"}))
    with pytest.raises(RandomizationError, match="unknown preset"):
        load_randomization(str(bad))


def test_same_seed_same_parameters_other_seed_different():
    cfg = load_randomization("wide")
    a = sample_params(cfg, np.random.default_rng(7), 32, 12)
    b = sample_params(cfg, np.random.default_rng(7), 32, 12)
    c = sample_params(cfg, np.random.default_rng(8), 32, 12)
    assert set(a) == set(PARAM_ITEMS)
    for name in a:
        assert a[name].tobytes() == b[name].tobytes(), name  # bit-identical
    for name in ("friction", "restitution", "added_mass", "motor_offset", "gravity_offset"):
        assert not np.array_equal(a[name], c[name]), name


def test_env_seed_fixes_params_and_model_fields(make_env):
    rand = load_randomization("wide")
    envs = [make_env(num_envs=4, rand=rand, seed=s) for s in (11, 11, 12)]
    for e in envs:
        for _ in range(3):
            e.step(np.full((4, 12), 0.3))
    for name in envs[0].params:
        assert envs[0].params[name].tobytes() == envs[1].params[name].tobytes()
    for field in ("geom_friction", "body_mass", "actuator_gainprm", "opt.gravity"):
        f0, f1, f2 = (e.engine.per_env(field) for e in envs)
        assert f0.tobytes() == f1.tobytes()
        assert not np.array_equal(f0, f2)
    np.testing.assert_array_equal(envs[0].engine.qpos, envs[1].engine.qpos)


def test_resampling_on_reset_touches_only_the_reset_envs(make_env):
    rand = RandomizationConfig()  # motor strength/offset: 'interval' (every reset and 4 s)
    env = make_env(num_envs=8, rand=rand, seed=1)
    env.step(zeros(env))
    before = {k: v.copy() for k, v in env.params.items()}
    fields_before = {f: env.engine.per_env(f).copy() for f in ("actuator_gainprm", "geom_friction")}
    finished = np.array([2, 6])
    env.step_count[finished] = env.max_steps - 1
    _, _, _, done, _ = env.step(zeros(env))
    assert done[finished].all()
    keep = ~done
    for name, val in env.params.items():
        np.testing.assert_array_equal(val[keep], before[name][keep], err_msg=name)
    for name in ("motor_strength", "motor_offset"):  # redrawn for the reset envs
        assert not np.isclose(env.params[name][finished], before[name][finished]).any()
    for name in ("friction", "restitution", "added_mass"):  # once per env: kept
        np.testing.assert_array_equal(env.params[name], before[name])
    gain = env.engine.per_env("actuator_gainprm")
    np.testing.assert_array_equal(gain[keep], fields_before["actuator_gainprm"][keep])
    np.testing.assert_allclose(
        gain[finished, :, 0], env.params["motor_strength"][finished, None] * env.kp
    )
    np.testing.assert_array_equal(
        env.engine.per_env("geom_friction"), fields_before["geom_friction"]
    )


def test_reset_schedule_of_a_model_item(make_env):
    """An item switched to 'reset' is redrawn at each reset and written into the model."""
    rand = replace(preset_off(), friction=replace(RandomizationConfig().friction, resample="reset"))
    env = make_env(num_envs=4, rand=rand, seed=2)
    before = env.params["friction"].copy()
    env.step_count[1] = env.max_steps - 1
    env.step(zeros(env))
    after = env.params["friction"]
    assert after[1] != before[1] and (after[[0, 2, 3]] == before[[0, 2, 3]]).all()
    np.testing.assert_allclose(env.engine.per_env("geom_friction")[:, 0, 0], after)


def test_interval_items_redraw_every_interval(make_env):
    base = RandomizationConfig().motor_strength
    rand = replace(preset_off(), motor_strength=replace(base, interval_s=0.1))
    env = make_env(num_envs=3, rand=rand, seed=3)
    first = env.params["motor_strength"].copy()
    for _ in range(5):
        env.step(zeros(env))
    np.testing.assert_array_equal(env.params["motor_strength"], first)
    env.step(zeros(env))
    assert not np.isclose(env.params["motor_strength"], first).any()


def test_resample_and_model_fields_are_pure():
    cfg = RandomizationConfig()
    rng = np.random.default_rng(0)
    p = sample_params(cfg, rng, 5, 12)
    snap = {k: v.copy() for k, v in p.items()}
    resample(cfg, p, rng, np.array([1, 3]), ("motor_strength", "friction"))
    for name in p:
        keep = [0, 2, 4]
        np.testing.assert_array_equal(p[name][keep], snap[name][keep])
    nominal = {
        "geom_friction": np.ones((3, 3)),
        "geom_solref": np.tile([0.02, 1.0], (3, 1)),
        "body_mass": np.ones(2),
        "body_ipos": np.zeros((2, 3)),
        "gravity": np.array([0, 0, -9.81]),
    }
    out = model_fields(nominal, p, np.arange(5), 1, np.full(12, 20.0), np.full(12, 0.5))
    np.testing.assert_allclose(out["geom_friction"][:, :, 0], p["friction"][:, None] * [1, 1, 1])
    np.testing.assert_allclose(out["body_mass"][:, 1], 1 + p["added_mass"])
    np.testing.assert_allclose(
        out["actuator_gainprm"][:, :, 0], 20.0 * p["motor_strength"][:, None] * np.ones(12)
    )
    assert nominal["geom_friction"].sum() == 9  # inputs untouched
