"""The levers of the short-budget study change the loss or the update exactly as their help says."""
import pytest
import torch

from is_core.config import preset
from is_core.maddpg import MADDPG, clip_member_gradients, member_grad_norm, to_members
from is_core.schemes.base import SchemeContext


def _learner(**kw):
    cfg = preset("tiny", env="PP-N2-v0", scheme="maddpg", seeds=(0, 1), **kw).resolve()
    return MADDPG(SchemeContext(seeds=(0, 1), n_agents=2, obs_dim=22, action_dim=2, config=cfg))


def _batch(b=16, seed=0):
    g = torch.Generator().manual_seed(seed)
    r = lambda *s: torch.rand(*s, generator=g) * 2 - 1
    return {"obs_prev": r(2, b, 2, 22), "act_prev": r(2, b, 2, 2), "msg_pp": r(2, b, 2, 0), "first": torch.zeros(2, b, 1),
            "obs": r(2, b, 2, 22), "act": r(2, b, 2, 2), "msg_prev": r(2, b, 2, 0), "reward": r(2, b, 2),
            "next_obs": r(2, b, 2, 22), "done": torch.zeros(2, b, 1)}


def test_action_reg_adds_exactly_the_pre_activation_penalty():
    plain, reg = _learner(), _learner(action_reg=1e-3)
    reg.load_state_dict(plain.state_dict())
    b = to_members(_batch())
    pre = plain.agents.policy(b["obs"], b["msg_prev"], pre_activation=True)
    want = plain.losses(b)["actor_loss"] + 1e-3 * pre.pow(2).mean(dim=(-2, -1))
    torch.testing.assert_close(reg.losses(b)["actor_loss"], want, rtol=0, atol=1e-7)
    assert plain.losses(b)["critic_loss"].equal(reg.losses(b)["critic_loss"])


def test_grad_clip_caps_each_members_norm_and_keeps_the_direction():
    p = torch.nn.Parameter(torch.zeros(2, 3, 4, 5))
    q = torch.nn.Parameter(torch.zeros(2, 3, 1, 5))
    p.grad = torch.randn(2, 3, 4, 5)
    q.grad = torch.randn(2, 3, 1, 5)
    p.grad[0, 0] *= 1e-3  # one member already below the cap
    q.grad[0, 0] *= 1e-3
    before = [p.grad.clone(), q.grad.clone()]
    norms = clip_member_gradients([p, q], 0.5)
    after = member_grad_norm([p, q])
    assert float(norms[0, 0]) < 0.5 and torch.equal(p.grad[0, 0], before[0][0, 0])
    big = norms > 0.5
    torch.testing.assert_close(after[big], torch.full_like(after[big], 0.5), rtol=1e-5, atol=1e-6)
    ratio = p.grad / before[0]
    torch.testing.assert_close(ratio, ratio[..., :1, :1].expand_as(ratio))  # one scale per member


def test_grad_clip_is_applied_in_the_update():
    clipped = _learner(grad_clip=1e-4)
    clipped.update(_batch())
    # the clip acts before Adam, so it shows in the recorded norm only as the input; check the grads themselves
    assert float(member_grad_norm(list(clipped.agents.actor.parameters())).max()) <= 1e-4 * (1 + 1e-4)
    assert float(member_grad_norm(list(clipped.critics.parameters())).max()) <= 1e-4 * (1 + 1e-4)


@pytest.mark.parametrize("field,value", [("action_reg", -1.0), ("grad_clip", 0.0)])
def test_levers_refuse_impossible_values(field, value):
    with pytest.raises(ValueError, match=field):
        preset("paper", **{field: value}).resolve()


def test_cuda_is_refused_up_front_without_a_device():
    if torch.cuda.is_available():
        pytest.skip("this machine has CUDA")
    with pytest.raises(ValueError, match="device: 'cuda' is not available"):
        preset("paper", device="cuda").resolve()
    with pytest.raises(ValueError, match="not a torch device"):
        preset("paper", device="gpu0").resolve()


def test_the_benchmark_refuses_cuda_up_front_without_a_device(monkeypatch, capsys):
    """As a new user would try it: `python -m is_core.bench --device cuda --quick` on a CPU machine
    exits with the usage error and the reason, before any case is built (no traceback)."""
    from is_core import bench

    monkeypatch.setattr(torch.cuda, "is_available", lambda: False)
    monkeypatch.setattr(bench, "load_reference", lambda: pytest.fail("the benchmark started before refusing the device"))
    with pytest.raises(SystemExit) as exit_:
        bench.main(["--device", "cuda", "--quick", "--out", "-"])
    assert exit_.value.code == 2
    err = capsys.readouterr().err
    assert "python -m is_core.bench: error: device: 'cuda' is not available on this machine" in err and "use device=cpu" in err
