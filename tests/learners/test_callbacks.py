"""The SB3 callbacks: ShieldCallback composes with a user's own callback in a
CallbackList, leaves no forward hook behind (after training, and when training raises),
makes the buffer hold the executed action through public attributes (and refuses a buffer
that does not store what it expects); StopTrainingOnMaxSteps stops exactly; the adapter
reads no private attribute of another object."""

from __future__ import annotations

import ast
import inspect
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

pytest.importorskip("stable_baselines3")

from stable_baselines3 import DQN, PPO
from stable_baselines3.common.buffers import ReplayBuffer
from stable_baselines3.common.callbacks import BaseCallback, CallbackList

import shieldkit.learners
from shieldkit._threads import torch_threads
from shieldkit.errors import InvalidInputError
from shieldkit.learners import ModelPreferences, make_learner, sb3
from shieldkit.learners.callbacks import ShieldCallback, StopTrainingOnMaxSteps
from shieldkit.learners.recorder import TimedShieldWrapper
from shieldkit.wrappers import ShieldWrapper
from tests._support.learners import cliff_env, cliff_shield

PARAMS = {"dqn": {"learning_starts": 50, "buffer_size": 1000},
          "ppo": {"n_steps": 64, "batch_size": 32, "n_epochs": 2}}
START = 36  # Cliff Walking's start cell: "right" falls into the cliff


@pytest.fixture(autouse=True)
def one_torch_thread():
    """The models trained here directly: one thread, as SB3Learner runs them (tiny
    networks are several times slower with two threads on two shared cores)."""
    with torch_threads(1):
        yield


class UserCallback(BaseCallback):
    """A user's own callback: sees every step, keeps each step's executed action."""

    def __init__(self):
        super().__init__()
        self.executed, self.started, self.ended = [], False, False

    def _on_training_start(self):
        self.started = True

    def _on_step(self):
        self.executed.extend(info["shield"]["executed"] for info in self.locals["infos"])
        return True

    def _on_training_end(self):
        self.ended = True


def _feeds(source: ModelPreferences, obs: int) -> bool:
    """Whether a forward pass of the model in ``obs`` feeds ``source`` (a hook is there):
    the next query in ``obs`` is then answered from that pass, not computed afresh."""
    import torch

    policy = source.model.policy
    with torch.no_grad():
        policy(policy.obs_to_tensor(obs)[0])  # DQN: q_net; PPO/A2C: policy and action_net
    reused = source.reused
    source(obs)
    return source.reused > reused


def _dqn_kwargs() -> list[dict]:
    """The default replay buffer, and SB3's n-step one where this SB3 has it."""
    extra = [{"n_steps": 3}] if "n_steps" in inspect.signature(DQN).parameters else []
    return [{}, *extra]


@pytest.mark.parametrize("kwargs", _dqn_kwargs(), ids=lambda k: str(k) or "default")
def test_in_a_callback_list_with_a_users_own_callback(kwargs):
    source = ModelPreferences("dqn")
    env = ShieldWrapper(cliff_env(), cliff_shield(), preferences=source)
    model = DQN("MlpPolicy", env, seed=1, device="cpu", **PARAMS["dqn"], **kwargs)
    ours, theirs = ShieldCallback(source), UserCallback()
    assert isinstance(ours, BaseCallback)
    model.learn(total_timesteps=300, callback=CallbackList([ours, theirs]))
    assert theirs.started and theirs.ended and len(theirs.executed) == 300
    buffer = model.replay_buffer
    assert np.array_equal(buffer.actions[:buffer.pos].reshape(-1), theirs.executed)
    assert ours.replaced > 20  # proposals the shield changed, replaced in the buffer
    assert source.reused > 0  # the hooks served the fallback during training ...
    assert not _feeds(source, START)  # ... and are gone after it


class LocalsWatcher(BaseCallback):
    """Told of each step after ShieldCallback: keeps the action arrays of
    ``collect_rollouts``' locals (the objects themselves and a copy taken now) and the
    step's proposals from ``info["shield"]``."""

    def __init__(self):
        super().__init__()
        self.seen = []
        self.changed = 0

    def _on_step(self):
        proposed = [int(info["shield"]["proposed"]) for info in self.locals["infos"]]
        self.changed += sum(info["shield"]["executed"] != info["shield"]["proposed"]
                            for info in self.locals["infos"])
        for key in ("actions", "buffer_actions", "clipped_actions"):
            if isinstance(self.locals.get(key), np.ndarray):
                array = self.locals[key]
                self.seen.append((key, array, array.copy(), proposed))
        return True


def check_locals_untouched(name, callback):
    """Train with ``callback`` then a :class:`LocalsWatcher`: every action array SB3
    showed its callbacks held the proposals when the watcher saw it, and still does."""
    algorithm = {"dqn": DQN, "ppo": PPO}[name]
    env = ShieldWrapper(cliff_env(), cliff_shield())
    model = algorithm("MlpPolicy", env, seed=1, device="cpu", **PARAMS[name])
    watcher = LocalsWatcher()
    model.learn(total_timesteps=256, callback=CallbackList([callback, watcher]))
    assert watcher.changed > 5  # steps whose executed action is not the proposal
    assert {key for key, *_ in watcher.seen} >= {"actions"}
    for key, array, copy, proposed in watcher.seen:
        assert copy.reshape(-1).tolist() == proposed, f"{key} holds {copy}, not {proposed}"
        np.testing.assert_array_equal(array, copy, err_msg=f"{key} written later")


@pytest.mark.parametrize("name", ["dqn", "ppo"])
def test_collect_rollouts_locals_are_read_not_written(name):
    """Issue 18, item 5: the executed action goes into the buffer, never into SB3's
    local variables."""
    callback = ShieldCallback()
    check_locals_untouched(name, callback)
    assert callback.replaced > 5  # ... where it did replace stored actions


class OverwritesLocals(ShieldCallback):
    """A planted defect: writes the executed actions into SB3's ``actions`` local."""

    def _on_step(self):
        actions = self.locals["actions"].reshape(-1)
        for env, info in enumerate(self.locals["infos"]):
            actions[env] = info["shield"]["executed"]
        return super()._on_step()


def test_the_locals_check_bites():
    # learn_from="proposed": the defect's own buffer check would stop it otherwise
    with pytest.raises(AssertionError, match=r"actions holds \[\d\], not \[\d\]"):
        check_locals_untouched("dqn", OverwritesLocals(learn_from="proposed"))


def test_a_rollout_start_forgets_the_cached_output():
    """SB3 updates the weights between rollouts: an output cached before must not answer
    after (the reuse within a rollout is what the hooks are for)."""
    import torch

    source = ModelPreferences("dqn")
    env = ShieldWrapper(cliff_env(), cliff_shield(), preferences=source)
    model = DQN("MlpPolicy", env, seed=0, device="cpu", **PARAMS["dqn"])
    callback = ShieldCallback(source)
    callback.init_callback(model)
    callback.on_training_start({}, {})
    callback.on_rollout_start()
    assert _feeds(source, START)  # within a rollout: reused
    obs = model.policy.obs_to_tensor(START)[0]
    with torch.no_grad():
        model.q_net(obs)  # SB3's forward pass, cached ...
        for parameter in model.q_net.parameters():  # ... then training changes the weights
            parameter.add_(0.1)
    callback.on_rollout_start()
    computed = source.computed
    answer = source(START)
    assert source.computed == computed + 1
    with torch.no_grad():
        np.testing.assert_array_equal(answer, model.q_net(obs)[0].numpy())
    callback.on_training_end()
    assert not source.attached and not _feeds(source, START)


class KeepingWrapper(TimedShieldWrapper):
    """Keeps the preference source the learner built."""

    def __init__(self, env, shield, *, preferences=None):
        super().__init__(env, shield, preferences=preferences)
        KeepingWrapper.source = preferences


@pytest.mark.parametrize("name", ["dqn", "ppo"])
def test_no_hook_remains_after_training(name, monkeypatch):
    monkeypatch.setattr(sb3, "TimedShieldWrapper", KeepingWrapper)
    make_learner(name, **PARAMS[name]).run(cliff_env(), cliff_shield(), seed=0, steps=200,
                                           max_steps=100)
    source = KeepingWrapper.source
    assert source.reused > 0 and not source.attached
    assert not _feeds(source, START)
    source.attach()  # the check sees a hook when there is one
    assert _feeds(source, START)
    source.detach()
    assert not _feeds(source, START)


class BreaksAfter(gym.Wrapper):
    """The environment raises at step ``after + 1``."""

    def __init__(self, env, after):
        super().__init__(env)
        self.after, self.steps = after, 0

    def step(self, action):
        self.steps += 1
        if self.steps > self.after:
            raise RuntimeError("the environment broke")
        return self.env.step(action)


def test_hooks_and_threads_are_restored_when_training_raises(monkeypatch):
    import torch

    monkeypatch.setattr(sb3, "TimedShieldWrapper", KeepingWrapper)
    threads = torch.get_num_threads()
    learner = make_learner("ppo", threads=threads + 1, **PARAMS["ppo"])
    with pytest.raises(RuntimeError, match="broke"):
        learner.run(BreaksAfter(cliff_env(), 100), cliff_shield(), seed=0, steps=300,
                    max_steps=100)
    source = KeepingWrapper.source
    assert source.reused > 0 and not _feeds(source, START)
    assert torch.get_num_threads() == threads


class Shifted(ReplayBuffer):
    """A planted defect: stores another action than the one it is given."""

    def add(self, obs, next_obs, action, reward, done, infos):
        super().add(obs, next_obs, (action + 1) % 4, reward, done, infos)


def test_a_buffer_that_does_not_hold_the_proposal_is_refused_not_overwritten():
    env = ShieldWrapper(cliff_env(), cliff_shield())
    model = DQN("MlpPolicy", env, seed=1, device="cpu", replay_buffer_class=Shifted,
                **PARAMS["dqn"])
    with pytest.raises(RuntimeError, match=r"holds \[\d\], not the proposed action \d"):
        model.learn(total_timesteps=200, callback=ShieldCallback())


def test_learning_from_the_executed_action_needs_a_shield_wrapper():
    model = DQN("MlpPolicy", cliff_env(), seed=0, device="cpu", **PARAMS["dqn"])
    with pytest.raises(RuntimeError, match="ShieldWrapper"):
        model.learn(total_timesteps=20, callback=ShieldCallback())
    model.learn(total_timesteps=20, callback=ShieldCallback(learn_from="proposed"))


def test_bad_arguments_are_named():
    with pytest.raises(InvalidInputError, match="learn_from == 'both'"):
        ShieldCallback(learn_from="both")
    with pytest.raises(InvalidInputError, match=r"preferences == .*ModelPreferences"):
        ShieldCallback(lambda obs: obs)
    with pytest.raises(InvalidInputError, match="max_steps == 0"):
        StopTrainingOnMaxSteps(0)


def test_stop_training_on_max_steps_counts_the_steps_of_each_learn_call():
    model = PPO("MlpPolicy", cliff_env(), seed=0, device="cpu", **PARAMS["ppo"])
    model.learn(total_timesteps=1000, callback=StopTrainingOnMaxSteps(100))
    assert model.num_timesteps == 100  # not the end of the rollout, 128
    model.learn(total_timesteps=1000, callback=StopTrainingOnMaxSteps(30),
                reset_num_timesteps=False)
    assert model.num_timesteps == 130


# ---------------------------------------------------------------- private attributes
LEARNERS = Path(shieldkit.learners.__file__).parent
_REFLECTION = ("getattr", "setattr", "hasattr", "delattr")


def _private(name: str) -> bool:
    return name.startswith("_") and not name.endswith("__")


def private_reads(source: str) -> list[str]:
    """``x._name`` on an object other than ``self``/``cls``/``super()``, and
    ``getattr(x, "_name", ...)``: what reading another object's private state looks like."""
    found = []
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.Attribute) and _private(node.attr):
            owner = node.value
            own = ((isinstance(owner, ast.Name) and owner.id in ("self", "cls"))
                   or (isinstance(owner, ast.Call) and isinstance(owner.func, ast.Name)
                       and owner.func.id == "super"))
            if not own:
                found.append(f"line {node.lineno}: .{node.attr}")
        elif (isinstance(node, ast.Call) and isinstance(node.func, ast.Name)
              and node.func.id in _REFLECTION and len(node.args) >= 2
              and isinstance(node.args[1], ast.Constant)
              and isinstance(node.args[1].value, str) and _private(node.args[1].value)):
            found.append(f"line {node.lineno}: {node.func.id}(..., {node.args[1].value!r})")
    return found


def test_the_adapter_reads_no_private_attribute_of_another_object():
    files = sorted(LEARNERS.glob("*.py"))
    assert {"sb3.py", "callbacks.py", "preferences.py", "recorder.py"} <= {f.name for f in files}
    for path in files:
        assert private_reads(path.read_text(encoding="utf-8")) == [], path.name


def test_the_private_attribute_check_bites():
    assert private_reads('n = int(getattr(self.model, "_n_updates", 0))') == [
        "line 1: getattr(..., '_n_updates')"]
    assert private_reads("obs = model._last_obs\nself._own = super()._gate(1)") == [
        "line 1: ._last_obs"]
