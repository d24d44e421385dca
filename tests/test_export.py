"""ONNX export, the deploy-side OnnxPolicy, and `s2r export onnx` / `s2r bench policy`."""

from __future__ import annotations

import json
import os
import re
import subprocess
import sys
from dataclasses import asdict
from pathlib import Path

import numpy as np
import onnx
import pytest
import torch
from click.testing import CliRunner

from hardware.onnx_policy import OnnxPolicy, PolicyFileError
from randomization.config import RandomizationConfig
from s2r.cli import main
from s2r.contract import ContractError
from s2r.env import EnvConfig
from s2r.robots import GO1
from student.export import ExportError, export_onnx, to_onnx
from student.modules import GRUStudent, MLPStudent
from teacher.checkpoint import build_actor, file_sha256, load_checkpoint, save_checkpoint
from teacher.modules import MLPActor

torch.set_num_threads(1)

# name -> kind, arch, obs_dim, hidden
SPECS = {
    "teacher": ("teacher", "mlp", 144, (256, 128, 64)),
    "mlp": ("student", "mlp", 420, (512, 256, 128)),
    "gru": ("student", "gru", 420, (128, 128, 64)),
}


def make_checkpoint(path: Path, name: str, seed: int = 0) -> Path:
    """A go1-backflip checkpoint with random weights and a non-trivial normalizer."""
    kind, arch, obs_dim, hidden = SPECS[name]
    torch.manual_seed(seed)
    if arch == "gru":
        net = GRUStudent(obs_dim, 12, 42, hidden[0], hidden[1:])
        last = net.head[-1]
    elif kind == "student":
        net = MLPStudent(obs_dim, 12, hidden, 42)
        last = net.net[-1]
    else:
        net = MLPActor(obs_dim, 12, hidden)
        last = net.net[-1]
    with torch.no_grad():  # actions of order 1, not the 0.01-scaled initial ones
        torch.nn.init.normal_(last.weight, 0.0, last.weight.shape[1] ** -0.5)
        net.normalizer.mean.normal_(0.0, 2.0)
        net.normalizer.var.uniform_(0.05, 4.0)
        net.normalizer.count.fill_(1e6)
    save_checkpoint(
        path,
        dict(
            kind=kind,
            arch=arch,
            task="go1-backflip",
            obs_dim=obs_dim,
            act_dim=12,
            hidden=hidden,
            frame_dim=42,
            actor=net.state_dict(),
            env=asdict(EnvConfig()),
            randomization=RandomizationConfig().to_dict(),
            step=100,
        ),
    )
    return path


@pytest.fixture(scope="module")
def exported(tmp_path_factory) -> dict:
    """name -> (checkpoint, onnx path, ExportResult), exported once for the module."""
    d = tmp_path_factory.mktemp("export")
    out = {}
    for name in SPECS:
        ck = make_checkpoint(d / f"{name}.pt", name)
        out[name] = (ck, d / f"{name}.onnx", export_onnx(ck, d / f"{name}.onnx"))
    return out


def torch_net(ckpt: Path) -> torch.nn.Module:
    return build_actor(load_checkpoint(ckpt)).eval()


def obs_like(net: torch.nn.Module, n: int, seed: int = 1) -> np.ndarray:
    rng = np.random.default_rng(seed)
    mean, var = net.normalizer.mean.numpy(), net.normalizer.var.numpy()
    return (mean + np.sqrt(var) * rng.standard_normal((n, len(mean))) * 2).astype(np.float32)


def meta_of(path: Path) -> dict[str, str]:
    return {p.key: p.value for p in onnx.load(str(path)).metadata_props}


def write_with_meta(model: onnx.ModelProto, meta: dict[str, str], path: Path) -> Path:
    del model.metadata_props[:]
    for k, v in meta.items():
        model.metadata_props.add(key=k, value=v)
    onnx.save(model, str(path))
    return path


# ------------------------------------------------------------------ export and contract
@pytest.mark.parametrize("name", list(SPECS))
def test_export_carries_the_contract(exported, name):
    ck, path, res = exported[name]
    kind, arch, obs_dim, hidden = SPECS[name]
    assert res.max_error <= 1e-5 and all(np.isfinite(list(res.errors.values())))
    assert [p.name for p in path.parent.iterdir() if p.name.startswith(".")] == []
    c = OnnxPolicy(str(path), robot_name="go1").contract
    assert (c.robot, c.task, c.kind, c.arch) == ("go1", "go1-backflip", kind, arch)
    assert (c.obs_dim, c.action_dim) == (obs_dim, 12)
    assert c.history == (3 if kind == "teacher" else 10)
    assert sum(s for _, s in c.frame_layout) == 42
    assert c.obs_layout[0] == ("projected_gravity[t-0]", 3)
    assert sum(s for _, s in c.obs_layout) == obs_dim
    assert (kind == "teacher") == (c.obs_layout[-1] == ("stage_onehot", 5))
    assert c.joint_names == list(GO1.joint_names)
    assert c.default_q == list(GO1.default_q) and c.kp == list(GO1.kp) and c.kd == list(GO1.kd)
    assert c.action_scale == 0.25 and c.ema == 0.5
    assert c.control_dt == pytest.approx(0.02) and c.physics_dt == pytest.approx(0.005)
    assert c.action_lag_steps == 6
    assert c.command == "trigger" and c.stages == ["stand", "sit", "jump", "air", "land"]
    assert c.recurrent_state == ([1, 1, 128] if arch == "gru" else [])
    assert c.s2r_version and c.checkpoint_sha256 == file_sha256(ck)
    assert "dynamo=False" in meta_of(path)["s2r.exporter"]


@pytest.mark.parametrize("name", list(SPECS))
def test_graph_has_named_io_dynamic_batch_and_opset(exported, name):
    model = onnx.load(str(exported[name][1]))
    assert [o.version for o in model.opset_import if o.domain in ("", "ai.onnx")] == [17]
    ins = {i.name: i for i in model.graph.input}
    outs = {o.name: o for o in model.graph.output}
    rec = SPECS[name][1] == "gru"
    assert list(ins) == (["obs", "h_in"] if rec else ["obs"])
    assert list(outs) == (["action", "h_out"] if rec else ["action"])
    batch = ins["obs"].type.tensor_type.shape.dim[0]
    assert batch.dim_param and not batch.HasField("dim_value")


def test_normalizer_is_in_the_graph(exported):
    ck, path, _ = exported["mlp"]
    net = torch_net(ck)
    x = obs_like(net, 16)
    got = OnnxPolicy(str(path)).act_batch(x)
    with torch.no_grad():
        with_norm = net(torch.from_numpy(x)).numpy()
        without = net.net(torch.from_numpy(x)).numpy()
    assert np.abs(got - with_norm).max() <= 1e-5
    assert np.abs(got - without).max() > 1e-2


# ------------------------------------------------------------------ runtime wrapper
@pytest.mark.parametrize("name", ["teacher", "mlp"])
def test_mlp_policy_matches_torch_any_batch(exported, name):
    ck, path, _ = exported[name]
    net, policy = torch_net(ck), OnnxPolicy(str(path), robot_name="go1")
    x = obs_like(net, 33)
    with torch.no_grad():
        ref = net(torch.from_numpy(x)).numpy()
    for b in (1, 5, 33):
        assert np.abs(policy.act_batch(x[:b]) - ref[:b]).max() <= 1e-5
    for i in range(5):
        a = policy.act(x[i])
        assert a.shape == (12,) and a.dtype == np.float32
        assert np.abs(a - ref[i]).max() <= 1e-5
    assert np.abs(policy.act(x[0].astype(np.float64)) - ref[0]).max() <= 1e-5
    assert np.abs(policy.act(x[0].tolist()) - ref[0]).max() <= 1e-5


def test_gru_policy_keeps_state_over_a_rollout(exported):
    ck, path, _ = exported["gru"]
    net, policy = torch_net(ck), OnnxPolicy(str(path), robot_name="go1")
    xs = obs_like(net, 60)
    h = torch.zeros(1, 1, 128)
    first = None
    with torch.no_grad():
        for t, x in enumerate(xs):
            ref, h = net(torch.from_numpy(x)[None], h)
            a = policy.act(x)
            first = a if t == 0 else first
            assert np.abs(a - ref[0].numpy()).max() <= 1e-5, t
    assert np.abs(policy.recurrent_state - h.numpy()).max() <= 1e-5
    assert np.abs(policy.recurrent_state).max() > 1e-3  # the state did move
    assert np.abs(policy.act(xs[0]) - first).max() > 1e-4  # a stateful step differs ...
    policy.reset()
    assert not policy.recurrent_state.any()
    assert np.array_equal(policy.act(xs[0]), first)  # ... and reset() starts over


def test_gru_act_batch_state(exported):
    ck, path, _ = exported["gru"]
    net, policy = torch_net(ck), OnnxPolicy(str(path))
    xs = obs_like(net, 40).reshape(10, 4, -1)
    h = torch.zeros(1, 4, 128)
    with torch.no_grad():
        for x in xs:
            ref, h = net(torch.from_numpy(x), h)
            assert np.abs(policy.act_batch(x) - ref.numpy()).max() <= 1e-5
    with pytest.raises(ValueError, match="call reset"):
        policy.act_batch(xs[0][:3])
    policy.reset()
    assert policy.act_batch(xs[0][:3]).shape == (3, 12)


def test_obs_checks_name_the_problem(exported):
    policy = OnnxPolicy(str(exported["teacher"][1]))
    c = policy.contract
    good = np.ones(c.obs_dim, np.float32)
    with pytest.raises(ValueError, match=r"shape \(145,\).*\(144,\)"):
        policy.act(np.ones(145, np.float32))
    with pytest.raises(ValueError, match="shape"):
        policy.act(good[None])
    with pytest.raises(ValueError, match=r"act_batch takes \(B, 144\)"):
        policy.act_batch(good)
    with pytest.raises(ValueError, match="act_batch takes"):
        policy.act_batch(np.ones((2, 143), np.float32))
    # a NaN in the second frame's joint velocities, an inf in the last element
    start = sum(s for n, s in c.obs_layout[: [n for n, _ in c.obs_layout].index("joint_vel[t-1]")])
    for idx, val, part in ((start + 2, np.nan, r"joint_vel\[t-1\]\[2\]"), (143, np.inf, "stage")):
        bad = good.copy()
        bad[idx] = val
        with pytest.raises(ValueError, match=f"non-finite.*{part}"):
            policy.act(bad)
        with pytest.raises(ValueError, match=f"row 1: .*non-finite.*{part}"):
            policy.act_batch(np.stack([good, bad]))
    big = good.astype(np.float64)
    big[0] = 1e300  # finite in float64, inf once cast to the policy's float32
    with pytest.raises(ValueError, match="non-finite"):
        policy.act(big)
    assert np.isfinite(policy.act(good)).all()  # still usable afterwards


# ------------------------------------------------------------------ refused files
def test_policy_for_another_robot_is_refused(exported, tmp_path):
    path = exported["mlp"][1]
    with pytest.raises(ContractError, match="robot 'go1', not 'h1'"):
        OnnxPolicy(str(path), robot_name="h1")
    with pytest.raises(ValueError, match="unknown robot"):
        OnnxPolicy(str(path), robot_name="spot")
    meta = meta_of(path)
    names = json.loads(meta["s2r.joint_names"])
    names[0], names[1] = names[1], names[0]
    swapped = write_with_meta(
        onnx.load(str(path)), {**meta, "s2r.joint_names": json.dumps(names)}, tmp_path / "s.onnx"
    )
    OnnxPolicy(str(swapped))  # loads without a robot to check against
    with pytest.raises(ContractError, match="joint order"):
        OnnxPolicy(str(swapped), robot_name="go1")


def test_truncated_missing_or_foreign_file(exported, tmp_path):
    data = exported["mlp"][1].read_bytes()
    for frac in (0.001, 0.5, 0.999):
        p = tmp_path / f"cut{frac}.onnx"
        p.write_bytes(data[: int(len(data) * frac)])
        with pytest.raises(ContractError, match="truncated|no s2r metadata|missing"):
            OnnxPolicy(str(p))
    p.write_bytes(data[: len(data) // 2])
    with pytest.raises(PolicyFileError, match="truncated or corrupt"):
        OnnxPolicy(str(p))
    with pytest.raises(PolicyFileError, match="cannot read"):
        OnnxPolicy(str(tmp_path / "nope.onnx"))
    (tmp_path / "text.onnx").write_text("not a model at all\n" * 10)
    with pytest.raises(PolicyFileError):
        OnnxPolicy(str(tmp_path / "text.onnx"))


def test_missing_metadata_is_refused(exported, tmp_path):
    path = exported["teacher"][1]
    with pytest.raises(ContractError, match="no s2r metadata"):
        OnnxPolicy(str(write_with_meta(onnx.load(str(path)), {}, tmp_path / "bare.onnx")))
    meta = meta_of(path)
    del meta["s2r.physics_dt"]
    with pytest.raises(ContractError, match="missing 's2r.physics_dt'"):
        OnnxPolicy(str(write_with_meta(onnx.load(str(path)), meta, tmp_path / "m.onnx")))
    meta = {**meta_of(path), "s2r.kp": "[20.0, "}
    with pytest.raises(ContractError, match="s2r.kp"):
        OnnxPolicy(str(write_with_meta(onnx.load(str(path)), meta, tmp_path / "j.onnx")))


@pytest.mark.parametrize(
    "obs_dim, act_dim, match", [(145, 12, "'obs' has 145 features"), (144, 13, "'action' has 13")]
)
def test_graph_of_the_wrong_shape_is_refused(exported, tmp_path, obs_dim, act_dim, match):
    contract = OnnxPolicy(str(exported["teacher"][1])).contract  # obs 144 -> 12
    model = to_onnx(MLPActor(obs_dim, act_dim).eval(), contract)
    path = tmp_path / "wrong.onnx"
    onnx.save(model, str(path))
    with pytest.raises(ContractError, match=match):
        OnnxPolicy(str(path))


def test_recurrent_contract_on_a_feedforward_graph_is_refused(exported, tmp_path):
    meta = meta_of(exported["gru"][1])
    model = onnx.load(str(exported["mlp"][1]))
    with pytest.raises(ContractError, match=r"graph inputs \['obs'\]"):
        OnnxPolicy(str(write_with_meta(model, meta, tmp_path / "x.onnx")))


# ------------------------------------------------------------------ failed exports
def test_export_over_tolerance_fails_and_leaves_nothing(exported, tmp_path):
    ck = exported["gru"][0]
    out = tmp_path / "sub" / "gru.onnx"
    with pytest.raises(ExportError, match=r"above the tolerance 1e-12"):
        export_onnx(ck, out, tol=1e-12)  # float32 GRU rounding is ~1e-7: always above
    assert not out.exists() and list(out.parent.iterdir()) == []
    r = CliRunner().invoke(main, ["export", "onnx", "--checkpoint", str(ck), "--out", str(out)])
    assert r.exit_code == 0, r.output
    out.write_bytes(b"old")  # a failed export keeps the previous file untouched
    args = ["export", "onnx", "--checkpoint", str(ck), "--out", str(out), "--tol", "1e-12"]
    r = CliRunner().invoke(main, args)
    assert r.exit_code != 0 and "above the tolerance" in r.output
    assert out.read_bytes() == b"old" and sorted(p.name for p in out.parent.iterdir()) == [
        "gru.onnx"
    ]


def test_export_refuses_bad_checkpoints(tmp_path):
    ck = make_checkpoint(tmp_path / "t.pt", "teacher")
    ck.write_bytes(ck.read_bytes()[:1000])
    r = CliRunner().invoke(
        main, ["export", "onnx", "--checkpoint", str(ck), "--out", str(tmp_path / "t.onnx")]
    )
    assert r.exit_code != 0 and "corrupt" in r.output and not (tmp_path / "t.onnx").exists()
    data = torch.load(make_checkpoint(tmp_path / "u.pt", "teacher"), weights_only=False)
    data["env"]["teacher_history"] = 4  # the 144-wide actor no longer fits the layout
    save_checkpoint(tmp_path / "u.pt", data)
    with pytest.raises(ExportError, match="obs_dim 144 .* has 186"):
        export_onnx(tmp_path / "u.pt", tmp_path / "u.onnx")


# ------------------------------------------------------------------ CLI
def test_cli_export_prints_the_error_and_bench_runs(tmp_path):
    ck = make_checkpoint(tmp_path / "student.pt", "mlp", seed=3)
    out = tmp_path / "exported" / "go1-backflip-student.onnx"
    r = CliRunner().invoke(main, ["export", "onnx", "--checkpoint", str(ck), "--out", str(out)])
    assert r.exit_code == 0, r.output
    err = float(re.search(r"onnxruntime vs torch, .*?: (\S+)", r.output).group(1))
    assert 0 < err <= 1e-5 and out.is_file()
    args = ["bench", "policy", "--onnx", str(out), "--checkpoint", str(ck), "--iters", "200"]
    r = CliRunner().invoke(main, [*args, "--json"])
    assert r.exit_code == 0, r.output
    res = json.loads(r.output)
    for side in ("onnx_wrapper", "torch_eager"):
        assert 0 < res[side]["p50_us"] <= res[side]["p99_us"]
    assert res["speedup_p50"] > 0 and res["threads"] == 1
    r = CliRunner().invoke(main, ["bench", "policy", "--onnx", str(out), "--iters", "50", "--json"])
    res = json.loads(r.output)
    assert "torch_eager" not in res and "--checkpoint" in res["torch_note"]
    other = make_checkpoint(tmp_path / "other.pt", "mlp", seed=4)
    args = ["bench", "policy", "--onnx", str(out), "--checkpoint", str(other)]
    r = CliRunner().invoke(main, args)
    assert r.exit_code != 0 and "not the checkpoint this ONNX was exported from" in r.output


def test_deploy_wrapper_does_not_import_torch(exported):
    code = (
        "import sys, numpy as np\n"
        "from hardware.onnx_policy import OnnxPolicy\n"
        f"p = OnnxPolicy({str(exported['gru'][1])!r}, robot_name='go1')\n"
        "a = p.act(np.ones(p.obs_dim, np.float32))\n"
        "assert a.shape == (12,), a.shape\n"
        "bad = [m for m in sys.modules if m == 'torch' or m.startswith('torch.')]\n"
        "assert not bad, bad[:5]\n"
    )
    env = {**os.environ, "OPENBLAS_NUM_THREADS": "1", "OMP_NUM_THREADS": "1"}
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env)
    assert r.returncode == 0, r.stderr[-2000:]


def test_scaled_error_is_relative_for_large_actions_and_catches_nan():
    from student.export import _scaled_error

    want = np.array([0.1, 50.0, -120.0])
    rounding = want * (1 + 1e-7)  # float32 rounding of a large action
    assert _scaled_error(rounding, want) < 1e-6
    assert _scaled_error(want + np.array([0.0, 0.01, 0.0]), want) > 1e-5  # a real mismatch
    assert _scaled_error(want + np.array([2e-5, 0.0, 0.0]), want) > 1e-5  # absolute when small
    assert np.isnan(_scaled_error(np.array([np.nan, 0.0, 0.0]), want))
