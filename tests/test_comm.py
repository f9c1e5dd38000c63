"""CommQNet: the neighbour mask, size invariance, the no-communication ablation, a DQN step, the QValueActor."""

from pathlib import Path

import pytest
import torch
from tensordict.nn import TensorDictModule
from torchrl.objectives import DQNLoss, SoftUpdate

from mapf_torchrl.comm import CommEnsemble, CommQNet, CommRound, StateSummary, make_comm_actor, neighbours
from mapf_torchrl.envs import MAPFEnv
from mapf_torchrl.envs.observations import FOV_CHANNELS, FOV_SCALARS

VIEW = (len(FOV_CHANNELS), 5, 5)


def inputs(positions, seed=0):
    g = torch.Generator().manual_seed(seed)
    n = len(positions)
    return (torch.rand(1, n, *VIEW, generator=g), torch.rand(1, n, len(FOV_SCALARS), generator=g),
            torch.tensor([positions]))


def net(**kw):
    torch.manual_seed(0)
    return CommQNet(view_shape=VIEW, hidden=32, comm_radius=2, max_neighbours=4, **kw).eval()


def test_agent_outside_radius_changes_nothing():
    # Agent 2 is within the radius of agent 1 only, agent 3 of nobody; agent 0 hears agent 1 alone.
    model = net(comm_rounds=1)
    view, scalars, positions = inputs([(3, 3), (3, 5), (3, 7), (12, 12)])
    q = model(view, scalars, positions)[0]
    moved = positions.clone()
    moved[0, 3] = torch.tensor([20, 0])
    view2, scalars2 = view.clone(), scalars.clone()
    view2[0, 2:] += 1.0  # agents 2 and 3 see and feel something else
    scalars2[0, 2:] -= 1.0
    q2 = model(view2, scalars2, moved)[0]
    torch.testing.assert_close(q2[0], q[0])  # agent 2 is at Chebyshev distance 4 > 2 from agent 0
    assert not torch.allclose(q2[1], q[1])  # ...but a neighbour of agent 1
    assert not torch.allclose(q2[2], q[2])


def test_neighbours_within_radius_nearest_first_and_capped():
    positions = torch.tensor([[[5, 5], [5, 6], [7, 7], [3, 5], [8, 5], [0, 0]]])
    index, valid, relative = neighbours(positions, radius=2, max_neighbours=2)
    assert index.shape == valid.shape == (1, 6, 2)
    assert index[0, 0].tolist() == [1, 3] and valid[0, 0].all()  # distances 1 and 2; (7, 7) is farther
    torch.testing.assert_close(relative[0, 0], torch.tensor([[0.0, 0.5], [-1.0, 0.0]]))
    assert not valid[0, 5].any()  # agent 5 hears nobody
    mask = torch.tensor([[True, False, True, True, True, True]])
    index, valid, _ = neighbours(positions, radius=2, max_neighbours=2, agent_mask=mask)
    assert index[0, 0].tolist() == [3, 2]  # padding agent 1 is heard by no one


def attention_reference(round_, h: torch.Tensor, index: torch.Tensor, valid: torch.Tensor,
                        relative: torch.Tensor) -> torch.Tensor:
    """:class:`CommRound`'s output the direct way: its ``nn.MultiheadAttention`` over the gathered key rows."""
    N, n, d = h.shape
    k = index.shape[-1]
    others = h.gather(1, index.reshape(N, n * k, 1).expand(N, n * k, d)).reshape(N, n, k, d)
    keys = torch.cat([h.unsqueeze(2), others], 2) + round_.position(
        torch.cat([torch.zeros_like(relative[..., :1, :]), relative], 2))
    masked = torch.cat([torch.zeros_like(valid[..., :1]), ~valid], 2)
    read, _ = round_.attention(h.reshape(N * n, 1, d), keys.reshape(N * n, k + 1, d), keys.reshape(N * n, k + 1, d),
                               key_padding_mask=masked.reshape(N * n, k + 1), need_weights=False)
    h = round_.norm1(h + read.reshape(N, n, d))
    return round_.norm2(h + round_.mlp(h))


def test_factored_attention_is_multihead_attention_over_the_key_rows():
    # CommRound projects before it gathers; in float64 that must be MultiheadAttention's own result and gradient.
    torch.manual_seed(0)
    round_ = CommRound(hidden=32, heads=4).double()
    cells = torch.stack([torch.randperm(49)[:6] for _ in range(16)])
    positions = torch.stack([cells // 7, cells % 7], -1)
    mask = torch.rand(16, 6) > 0.3  # padding agents too: some agents hear nobody
    index, valid, relative = neighbours(positions, radius=2, max_neighbours=3, agent_mask=mask)
    assert not valid.all() and valid.any()
    h = torch.randn(16, 6, 32, dtype=torch.float64, requires_grad=True)
    out, ref = (f(h, index, valid, relative.double()) for f in (round_, lambda *a: attention_reference(round_, *a)))
    torch.testing.assert_close(out, ref, rtol=1e-10, atol=1e-12)
    weights = torch.randn_like(ref)  # a loss whose gradient reaches every parameter
    for got, want in zip(torch.autograd.grad((out * weights).sum(), [h, *round_.parameters()]),
                         torch.autograd.grad((ref * weights).sum(), [h, *round_.parameters()])):
        torch.testing.assert_close(got, want, rtol=1e-10, atol=1e-12)


def test_no_communication_rounds_means_independent_agents():
    model = net(comm_rounds=0)
    view, scalars, positions = inputs([(0, 0), (0, 1), (1, 0), (1, 1)])
    q = model(view, scalars, positions)
    for i in range(4):
        alone = model(view[:, i:i + 1], scalars[:, i:i + 1], positions[:, i:i + 1])
        torch.testing.assert_close(alone[0, 0], q[0, i])


def test_padding_agents_are_not_heard():
    model = net(comm_rounds=2)
    view, scalars, positions = inputs([(0, 0), (0, 1), (1, 1)])
    mask = torch.tensor([[True, True, False]])
    q = model(view, scalars, positions, mask)
    torch.testing.assert_close(q[:, :2], model(view[:, :2], scalars[:, :2], positions[:, :2]))


def test_output_shape_invariant_to_map_and_agents():
    model = None
    for H, W, n in [(6, 6, 2), (12, 9, 5), (10, 12, 7)]:
        env = MAPFEnv.random(H, W, n, batch_size=(2,), action_mode="factored", observation="fov", fov_radius=3,
                             seed=0)
        actor = model or make_comm_actor(env, hidden=32, comm_rounds=2)
        model = actor
        td = actor(env.reset())
        assert td["agents", "action_value"].shape == (2, n, 5)
        assert td["agents", "action"].shape == (2, n)


def test_actor_masks_actions_and_emits_a_size_free_state():
    env = MAPFEnv.random(8, 8, 3, batch_size=(2,), action_mode="factored", observation="fov", action_mask=True,
                         seed=0)
    actor = make_comm_actor(env, hidden=32, emit_embedding=True)
    td = actor(env.reset())
    chosen = td["agents", "action_mask"].gather(-1, td["agents", "action"].unsqueeze(-1))
    assert chosen.all()
    assert td["agents", "embedding"].shape == (2, 3, 32) and td["comm_state"].shape == (2, 64)
    torch.testing.assert_close(td["comm_state"], StateSummary()(td["agents", "embedding"]))


def test_an_ensemble_is_the_mean_of_its_members_q_values_and_embeddings():
    a, b = net(emit_embedding=True), net(emit_embedding=True)
    torch.nn.init.normal_(b.scalars.weight)  # another network of the same shape
    x = inputs([(3, 3), (3, 5), (12, 12)])
    (qa, ha), (qb, hb) = a(*x), b(*x)
    q, h = CommEnsemble([a, b])(*x)
    assert not torch.allclose(qa, qb) and not torch.allclose(ha, hb)
    torch.testing.assert_close(q, (qa + qb) / 2)
    torch.testing.assert_close(h, (ha + hb) / 2)
    env = MAPFEnv.random(8, 8, 3, batch_size=(2,), action_mode="factored", observation="fov", seed=0)
    assert isinstance(make_comm_actor(env, hidden=32, ensemble=3).module[0].module, CommEnsemble)


def test_bad_env():
    env = MAPFEnv.random(6, 6, 2, action_mode="factored", observation="distance")
    with pytest.raises(ValueError, match="observation=fov"):
        make_comm_actor(env)
    with pytest.raises(ValueError, match="comm_radius >= 1"):
        CommQNet(comm_radius=0)


def test_dqn_train_step_on_agent_keys():
    env = MAPFEnv.random(7, 7, 3, batch_size=(4,), action_mode="factored", observation="fov", fov_radius=2,
                         max_steps=8, seed=0)
    actor = make_comm_actor(env, hidden=16, conv_channels=8, comm_rounds=1)
    with torch.no_grad():
        data = env.rollout(4, actor).reshape(-1)
    agents = data["next", "agents"]
    for key in ("done", "terminated"):  # the shared flags, per agent
        agents.set(key, data["next", key].unsqueeze(-2).expand(*agents.batch_size, 1))
    loss = DQNLoss(actor, action_space="categorical", delay_value=True)
    loss.set_keys(action_value=("agents", "action_value"), action=("agents", "action"),
                  value=("agents", "chosen_action_value"), reward=("agents", "reward"),
                  done=("agents", "done"), terminated=("agents", "terminated"))
    updater = SoftUpdate(loss, eps=0.9)
    optim = torch.optim.Adam(loss.parameters(), lr=1e-3)
    before = [p.detach().clone() for p in actor.parameters()]
    value = loss(data)["loss"]
    assert torch.isfinite(value)
    value.backward()
    optim.step()
    updater.step()
    assert any(not torch.equal(b, p) for b, p in zip(before, actor.parameters()))


def test_qmix_train_step_on_the_pooled_state():
    from torchrl.modules.models.multiagent import QMixer
    from torchrl.objectives.multiagent import QMixerLoss

    env = MAPFEnv.random(7, 7, 3, batch_size=(4,), action_mode="factored", observation="fov", fov_radius=2,
                         max_steps=8, seed=0)
    actor = make_comm_actor(env, hidden=16, conv_channels=8, comm_rounds=1, emit_embedding=True)
    with torch.no_grad():
        data = env.rollout(4, actor).reshape(-1)
    mixer = TensorDictModule(QMixer(state_shape=(32,), mixing_embed_dim=8, n_agents=3, device="cpu"),
                             in_keys=[("agents", "chosen_action_value"), "comm_state"],
                             out_keys=["chosen_action_value"])
    loss = QMixerLoss(actor, mixer, delay_value=True, action_space="categorical")
    SoftUpdate(loss, eps=0.9)
    value = loss(data)["loss"]
    value.backward()
    assert torch.isfinite(value)
    assert actor.module[0].module[0].module.conv[0].weight.grad.abs().sum() > 0


def test_fov_comm_trains_and_evaluates_shielded(tmp_path):
    """``algo=qmix observation=fov model=comm`` trains (its greedy evaluations play the pure policy), and
    ``evaluate shield=pibt`` plays it through the shield. iql and vdn build and update in test_options."""
    import json

    from conftest import compose_train, run_in_process, tiny
    from mapf_torchrl.train import train

    train(compose_train("algo=qmix", "observation=fov", "model=comm", "env=tiny_4x4",
                        *tiny("total_frames=1024", "gif=false", "model.comm_rounds=1")), tmp_path)
    assert json.loads((tmp_path / "eval.json").read_text())["frames"] == 1024
    proc = run_in_process("evaluate", f"run_dir={tmp_path}", "episodes=2", "gif=false", "shield=pibt", cwd=tmp_path)
    out = proc.stdout.strip().splitlines()[-1].split("|")[-1].strip()
    result = json.loads((Path(out) / "eval.json").read_text())
    assert result["shield"] == "pibt" and result["collisions_per_episode"] == 0
