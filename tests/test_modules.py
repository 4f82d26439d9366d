"""The batched dueling Q-networks: known answers, independence, seeding, deployment."""

import pytest
import torch
import torch.nn.functional as F
from helpers import needs_compiler

from sosrl.envs import BoxPushingEnv
from sosrl.modules import (
    BatchedDuelingQNet,
    CompiledActing,
    TensorOutModule,
    exploration,
    exploring_policy,
    greedy_actions,
    q_actor,
    q_net_for_env,
)


def reference(net: BatchedDuelingQNet, k: int, x: torch.Tensor) -> torch.Tensor:
    """Network k evaluated as an ordinary MLP with F.linear."""
    h = x
    last = len(net.weights) - 1
    for i, (w, b) in enumerate(zip(net.weights, net.biases, strict=True)):
        h = F.linear(h, w[k].T, b[k, 0])
        if i < last:
            h = torch.relu(h)
    v, a = h[..., :1], h[..., 1:]
    return v + a - a.mean(-1, keepdim=True)


@pytest.mark.parametrize("graph", [True, False], ids=["with_autograd", "no_grad"])
@pytest.mark.parametrize("hidden", [(16,), (64, 128)])
def test_matches_a_plain_mlp_per_network(hidden, graph):
    # Without autograd, mini-batches take the transposed (features-major) products.
    net = BatchedDuelingQNet(3, 2, 9, hidden, 6, dtype=torch.float64)
    x = torch.randn(5, 3, 2, 9, dtype=torch.float64)
    with torch.set_grad_enabled(graph):
        q = net(x)
    assert q.shape == (5, 3, 2, 6)
    assert q.requires_grad == graph
    for r in range(3):
        for n in range(2):
            assert torch.allclose(q[:, r, n], reference(net, r * 2 + n, x[:, r, n]))


def test_dueling_head_centres_the_advantage():
    net = BatchedDuelingQNet(2, 2, 4, (8,), 6, dtype=torch.float64)
    x = torch.randn(7, 2, 2, 4, dtype=torch.float64)
    q = net(x)
    h = x
    for w, b in zip(net.weights[:-1], net.biases[:-1], strict=True):
        h = torch.relu(
            torch.einsum("brnf,rnfo->brno", h, w.view(2, 2, *w.shape[1:])) + b.view(2, 2, -1)
        )
    w, b = net.weights[-1], net.biases[-1]
    out = torch.einsum("brnf,rnfo->brno", h, w.view(2, 2, *w.shape[1:])) + b.view(2, 2, -1)
    assert torch.allclose(q.mean(-1), out[..., 0])  # mean over actions of Q is V


def test_gradients_stay_in_their_own_network():
    net = BatchedDuelingQNet(4, 3, 9, (16,))
    x = torch.randn(32, 4, 3, 9)
    net(x)[:, 2, 1].sum().backward()  # only run 2, agent 1
    k = 2 * 3 + 1
    for p in [*net.weights, *net.biases]:
        grad = p.grad.clone()
        assert grad[k].abs().sum() > 0
        grad[k] = 0
        assert torch.all(grad == 0)


def test_one_runs_inputs_do_not_move_another_runs_gradients():
    def grads(x):
        net = BatchedDuelingQNet(3, 2, 9, (16,), seeds=[1, 2, 3])
        (net(x) ** 2).sum().backward()
        return [p.grad for p in [*net.weights, *net.biases]]

    x = torch.randn(32, 3, 2, 9)
    y = x.clone()
    y[:, 1] += torch.randn_like(y[:, 1])  # change run 1's data only
    for gx, gy in zip(grads(x), grads(y), strict=True):
        assert torch.equal(gx[:2], gy[:2]) and torch.equal(gx[4:], gy[4:])  # runs 0 and 2
        assert not torch.equal(gx[2:4], gy[2:4])


def test_a_runs_initial_weights_depend_only_on_its_seed():
    big = BatchedDuelingQNet(3, 2, 9, (16,), seeds=[10, 11, 12])
    alone = BatchedDuelingQNet(1, 2, 9, (16,), seeds=[11])
    for wb, wa in zip(big.weights, alone.weights, strict=True):
        assert torch.equal(wb[2:4], wa)
        assert not torch.equal(wb[0:2], wb[2:4])  # different seeds differ
    again = BatchedDuelingQNet(3, 2, 9, (16,), seeds=[10, 11, 12])
    assert all(torch.equal(a, b) for a, b in zip(big.parameters(), again.parameters(), strict=True))
    # Agents of one run get different networks too.
    assert not torch.equal(big.weights[0][0], big.weights[0][1])


def test_select_deploys_any_assignment():
    net = BatchedDuelingQNet(2, 3, 9, (16,), dtype=torch.float64)
    assign = torch.tensor([[0, 0, 5, 3], [1, 2, 4, 4]])  # 2 worlds of 4 agents
    team = net.select(assign)
    assert (team.n_runs, team.n_agents) == (2, 4)
    x = torch.randn(6, 2, 4, 9, dtype=torch.float64)
    q = team(x)
    for w in range(2):
        for m in range(4):
            assert torch.allclose(q[:, w, m], reference(net, int(assign[w, m]), x[:, w, m]))
    # A copy: training the deployment does not touch the trained networks.
    team.weights[0].data.zero_()
    assert net.weights[0].abs().sum() > 0
    with pytest.raises(ValueError, match="indices"):
        net.select(torch.tensor([[6]]))


def test_rejects_bad_shapes_and_sizes():
    net = BatchedDuelingQNet(2, 3, 9)
    with pytest.raises(ValueError, match="runs, agents, features"):
        net(torch.zeros(3, 2, 9))
    with pytest.raises(ValueError, match="n_agents"):
        BatchedDuelingQNet(2, 0, 9)
    with pytest.raises(ValueError, match="one seed per run"):
        BatchedDuelingQNet(2, 3, 9, seeds=[1])


def test_stock_torchrl_policy_from_env_specs():
    env = BoxPushingEnv(4, 3, seed=0)
    net = q_net_for_env(env, (16,))
    assert (net.n_runs, net.n_agents, net.in_features, net.n_actions) == (4, 3, 9, 6)
    actor = q_actor(net, env.full_action_spec)
    td = actor(env.reset())
    q = td["agents", "action_value"]
    assert torch.equal(td["agents", "action"], q.argmax(-1))
    assert torch.equal(td["agents", "action"], greedy_actions(net, td["agents", "observation"]))
    chosen = td["agents", "chosen_action_value"]
    assert torch.allclose(chosen[..., 0], q.max(-1).values)


def test_exploration_anneals_and_explores():
    env = BoxPushingEnv(200, 5, seed=0)
    net = q_net_for_env(env, (16,))
    actor = q_actor(net, env.full_action_spec)
    explore = exploration(env.full_action_spec, 1.0, 0.0, 10)
    policy = exploring_policy(actor, explore)
    td = env.reset()
    torch.manual_seed(0)
    random = policy(td.clone())["agents", "action"]
    greedy = actor(td.clone())["agents", "action"]
    assert (random != greedy).float().mean() > 0.5  # eps = 1: mostly not the greedy action
    explore.step(10)
    assert explore.eps.item() == pytest.approx(0.0)
    assert torch.equal(policy(td.clone())["agents", "action"], greedy)


def test_a_self_annealing_exploration_draws_with_epsilon_as_it_was_before_the_call():
    env = BoxPushingEnv(200, 5, seed=0)
    actor = q_actor(q_net_for_env(env, (16,)), env.full_action_spec)
    # ε falls from 1 to 0 in one anneal, after every call past the first: the first two calls
    # draw at ε = 1 (the anneal comes after the second's draws), every later one at ε = 0.
    explore = exploration(env.full_action_spec, 1.0, 0.0, 1, anneal_after=1)
    policy = exploring_policy(actor, explore)
    td = env.reset()
    greedy = actor(td.clone())["agents", "action"]
    chosen = [policy(td.clone())["agents", "action"] for _ in range(3)]
    assert [(c != greedy).float().mean() > 0.5 for c in chosen] == [True, True, False]
    assert torch.equal(chosen[2], greedy) and explore.eps.item() == 0.0 and explore.calls == 3


def test_target_weights_swapped_in_by_the_loss_are_not_differentiated():
    # DQNLoss evaluates its target by swapping plain tensors into the module (to_module); no
    # graph may be built through them, or every update would also differentiate the target.
    from sosrl.experiment import TrainConfig
    from sosrl.trainers.components import make_loss, make_target_updater

    env = BoxPushingEnv(3, 2, seed=0)
    net = q_net_for_env(env, (16, 8))
    loss = make_loss(q_actor(net, env.full_action_spec), TrainConfig(runs=3))
    make_target_updater(loss, 200)
    obs = torch.rand(4, 3, 2, net.in_features)
    assert net(obs).requires_grad  # the online weights are trained
    target = loss.target_value_network_params
    with target.to_module(loss.value_network, preserve_module_state=False):  # as DQNLoss does
        assert not loss.value_network[0].module(obs).requires_grad


def test_double_dqn_loss_runs():
    from sosrl.experiment import TrainConfig
    from sosrl.trainers.components import make_loss

    env = BoxPushingEnv(2, 2, seed=0)
    net = q_net_for_env(env, (16,))
    loss = make_loss(q_actor(net, env.full_action_spec), TrainConfig(runs=2, double_dqn=True))
    td = env.rollout(3, q_actor(net, env.full_action_spec))
    sample = td.transpose(0, 1).contiguous()  # [T, R]: the runs dimension stays second
    nxt = sample["next"]
    for key in ("done", "terminated"):
        nxt[("agents", key)] = nxt[key][:, :, None].expand(-1, -1, 2, 1)
    out = loss(sample)["loss"]
    assert out.shape[:3] == (3, 2, 2) and torch.isfinite(out).all()


def test_tensor_out_module_writes_what_tensordict_module_writes():
    from tensordict import TensorDict
    from tensordict.nn import TensorDictModule

    def split(x):
        return x * 2, x.sum(-1, keepdim=True)

    td = TensorDict({"agents": {"observation": torch.randn(4, 3, 9)}}, batch_size=[4])
    keys = dict(in_keys=[("agents", "observation")], out_keys=[("agents", "a"), ("agents", "b")])
    ours, stock = (
        TensorOutModule(split, **keys)(td.clone()),
        TensorDictModule(split, **keys)(td.clone()),
    )
    assert set(ours.keys(True, True)) == set(stock.keys(True, True))
    assert (ours == stock).all()
    # Outputs that are not plain tensors take the stock path.
    nested = TensorOutModule(
        lambda x: TensorDict(y=x, batch_size=x.shape[:1]), in_keys=["x"], out_keys=["out"]
    )(TensorDict(x=torch.ones(2, 1), batch_size=[2]))
    assert torch.equal(nested["out", "y"], torch.ones(2, 1))


@pytest.mark.slow
@needs_compiler
@pytest.mark.parametrize("hidden", [(16,), (64, 128)])
def test_compiled_acting_follows_the_networks_own_parameters(hidden):
    from torch._dynamo.utils import counters

    counters.clear()
    net = BatchedDuelingQNet(3, 2, 9, hidden, 6)
    acting = CompiledActing(net)
    assert [*acting.parameters()] == [*net.parameters()]  # shared, not copied
    x = torch.randn(3, 2, 9)
    with torch.no_grad():
        assert torch.allclose(acting(x), net(x), atol=1e-6)
        net.weights[0].mul_(-2.0)  # an optimizer's in-place step: acting sees it
        q = acting(x)
    assert torch.allclose(q, net(x), atol=1e-6)
    assert not q.requires_grad
    assert not counters["graph_break"], dict(counters["graph_break"])
    assert counters["stats"]["unique_graphs"] == 1  # the weight change did not recompile
    # Mini-batches and calls that build a graph go to the module itself.
    batch = torch.randn(4, 3, 2, 9)
    assert torch.equal(acting(batch), net(batch))
    assert acting(x).requires_grad


def test_max_q_is_the_max_over_actions_in_any_layout():
    from sosrl.modules.dueling import max_q

    q = torch.randn(4, 6, 8)  # [networks, actions, batch]: features-major products
    strided = q.transpose(1, 2)  # [networks, batch, actions], actions not contiguous
    for x in (strided, strided.contiguous()):
        assert torch.equal(max_q(x), x.amax(-1, keepdim=True))
    with_nan = strided.clone()
    with_nan[0, 0, 3] = float("nan")
    assert max_q(with_nan.transpose(1, 2).contiguous().transpose(1, 2))[0, 0].isnan()
