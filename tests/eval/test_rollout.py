"""The one evaluation loop (eval/rollout.py) over the env's opt-in diagnostics, and its three callers' figures.

``tests/data/eval_loop_reference.json`` holds the figures of the same tiny runs made at
4138d18, before the loop was one, when each caller stepped the env itself and re-read
the simulator: the ported callers must give them again (under the names kept for the
one box-trial summary, mapped in :data:`RENAMED`).
"""

import json
from pathlib import Path

import pytest
import torch
from torchrl.envs import TransformedEnv
from torchrl.envs.utils import check_env_specs

from parkour_torchrl.envs import ParkourEnv
from parkour_torchrl.eval import box_env_kwargs, evaluate_locomotion, run_box_benchmark, zero_action_policy
from parkour_torchrl.eval.rollout import diagnostics_on, rollout
from parkour_torchrl.modules.teacher import TeacherModel, teacher_env_transforms

REFERENCE = json.loads((Path(__file__).parents[1] / "data" / "eval_loop_reference.json").read_text())
TINY = {"num_rows": 1, "num_cols": 2}
#: the sim-to-sim report's names at 4138d18 -> the one summary's (eval.box_benchmark.summarize_trials)
RENAMED = {"fall_rate": "fall_fraction", "reached_top_rate": "reached_top_fraction",
           "mean_scrambling_time": "scrambling_time", "mean_forward_distance": "forward_distance",
           "mean_goals_passed": "goals_reached", "success_interval": "interval", "goals_passed": "goals_reached"}


def _sums(t):
    t = t.detach().double()
    return [float(t.sum()), float(t.square().sum())]


@pytest.fixture(scope="module")
def teacher():
    torch.manual_seed(0)
    return TeacherModel("mlp_small")


def _grid_env():
    return TransformedEnv(ParkourEnv(num_envs=4, terrain={"num_rows": 2, "num_cols": 2, "seed": 0}, num_threads=1,
                                     seed=0), teacher_env_transforms(noise=False))


def test_evaluate_locomotion_gives_the_figures_it_gave_before_the_loop_was_one(teacher):
    result = evaluate_locomotion(_grid_env, teacher.policy, seconds=1.0, levels="spread")
    assert {k: result[k] for k in ("per_env", "mean", "diverged", "seconds")} == REFERENCE["locomotion"]

    def every_cell_an_edge():
        env = _grid_env()
        env.base_env.terrain.edge_mask = torch.ones_like(env.base_env.terrain.edge_mask)
        return env

    edges = evaluate_locomotion(every_cell_an_edge, teacher.policy, seconds=0.6)["per_env"]
    assert edges == REFERENCE["locomotion_edges"] and min(edges["edge_violations"]) > 0


def test_the_box_benchmark_gives_the_figures_it_gave_before(teacher):
    box = lambda: TransformedEnv(ParkourEnv(seed=0, **box_env_kwargs({"num_threads": 1}, trials=2)),  # noqa: E731
                                 teacher_env_transforms(noise=True))
    result = run_box_benchmark(box, teacher.policy, time_limit=0.6, seed=1, noise=True)
    assert result["trials"] == REFERENCE["box"]["trials"]
    summary = dict(result["summary"])
    assert summary.pop("goals_reached") == 0.0  # the one summary also averages the goals where trials have them
    assert summary == REFERENCE["box"]["summary"]


def test_record_rollout_gives_the_recording_it_gave_before():
    from parkour_torchrl.eval.expert_rollout import record_rollout

    torch.manual_seed(0)
    moe = TeacherModel("moe")
    with torch.no_grad():
        moe.actor.net.moe.w_gate.normal_(0, 0.1)
    env = TransformedEnv(ParkourEnv(num_envs=2, terrain=TINY, num_threads=1, seed=0), teacher_env_transforms(noise=False))
    rec = record_rollout(env, moe.policy, moe.actor.net, steps=12, seed=0)
    expected = REFERENCE["rollout"]
    for key in ("gates", "contacts", "base_pos", "foot_pos", "goal_index", "valid", "fell", "inputs"):
        assert _sums(rec[key]) == pytest.approx(expected[key], rel=1e-12, abs=1e-12), key
    assert rec["fell"].tolist() == expected["fell_list"]
    assert "diagnostics" not in env.observation_spec.keys()  # switched on for the recording only


def test_the_in_env_box_trials_give_the_report_they_gave_in_deploy_sim2sim_before():
    from parkour_torchrl.eval.box_trials import BoxTrialConfig, env_box_trials
    from parkour_torchrl.modules.student import StudentModel

    torch.manual_seed(0)
    student = StudentModel.from_teacher(TeacherModel("mlp_small")).deploy()
    report = env_box_trials(student, BoxTrialConfig(trials=2, seconds=0.3))
    expected = {RENAMED.get(k, k): v for k, v in REFERENCE["env_box_trials"].items()}
    expected["per_trial"] = [{RENAMED.get(k, k): v for k, v in t.items()} for t in expected["per_trial"]]
    expected["successes"], expected["confidence"] = 0, 0.95  # the one summary's count and coverage
    assert report == expected


def test_diagnostics_are_opt_in_keys_of_the_specs_and_outputs_and_equal_the_simulator_state():
    plain = ParkourEnv(2, terrain=TINY, num_threads=1, seed=0)
    assert "diagnostics" not in plain.observation_spec.keys()
    assert "diagnostics" not in plain.rollout(2)["next"].keys()
    env = ParkourEnv(2, terrain=TINY, num_threads=1, seed=0, diagnostics=True)
    check_env_specs(env)
    td = env.reset()
    assert torch.equal(td["diagnostics", "qpos"], env.sim.qpos)
    td = env.step(td.set("action", torch.full((2, 12), 0.5)))["next"]
    d, i = td["diagnostics"], env.indices
    assert torch.equal(d["base_pos"], env.sim.qpos[:, i.base_qpos : i.base_qpos + 3])
    assert torch.equal(d["foot_pos"], env.sim.geom_xpos[:, list(i.foot_geoms)])
    assert d["base_pos"].dtype == torch.float64 and d["foot_contact"].dtype == torch.bool
    assert torch.equal(d["goal_index"][:, 0], env.goal_index)
    with pytest.raises(Exception, match="diagnostics must be true or false, got 1"):
        env.diagnostics = 1


def test_diagnostics_on_switches_them_for_a_block_through_the_wrappers_and_restores_the_setting():
    env = TransformedEnv(ParkourEnv(2, terrain=TINY, num_threads=1, seed=0), teacher_env_transforms(noise=False))
    with diagnostics_on(env):
        assert "diagnostics" in env.observation_spec.keys()
        check_env_specs(env)
    assert "diagnostics" not in env.observation_spec.keys() and not env.base_env.diagnostics
    on = ParkourEnv(2, terrain=TINY, num_threads=1, seed=0, diagnostics=True)
    with diagnostics_on(on):
        pass
    assert on.diagnostics  # an env built with them keeps them


def test_rollout_shows_every_step_to_the_observers_and_stops_once_every_episode_ended():
    env = ParkourEnv(2, terrain=TINY, num_threads=1, seed=0, episode_length_s=0.1, diagnostics=True)
    seen = []
    steps = rollout(env, zero_action_policy(), env.reset(), 20, observers=[lambda s: seen.append(s)])
    assert steps == len(seen) == 5  # the time-out of both episodes after 0.1 s
    assert [s.step for s in seen] == [1, 2, 3, 4, 5] and all(bool(s.active.all()) for s in seen)
    assert seen[-1].diagnostics["base_pos"].shape == (2, 3)
    longer = []
    assert rollout(env, zero_action_policy(), env.reset(), 8, observers=[longer.append], stop_when_done=False) == 8
    assert not bool(longer[-1].active.any())  # both ended at step 5, stepped on unobserved


def test_the_box_trials_have_one_record_and_one_summary():
    from parkour_torchrl.eval import box_benchmark

    for gone in ("BoxTrialResult", "summarize_box"):
        assert not hasattr(box_benchmark, gone)
    import parkour_torchrl.deploy.sim2sim as cli

    for gone in ("TrialRecord", "summarize_trials", "env_box_trials", "run_trial"):
        assert gone not in cli.__all__


def make_diagnosing_env() -> ParkourEnv:  # module level: the spawned workers import it
    return ParkourEnv(2, terrain=TINY, num_threads=1, seed=0, diagnostics=True)


@pytest.mark.slow
def test_the_loop_and_its_observers_run_over_a_parallel_env():
    # the observers read keys, not the simulator: a ParallelEnv's workers hand them over like any observation
    from torchrl.envs import ParallelEnv

    env = ParallelEnv(2, make_diagnosing_env, mp_start_method="spawn")
    try:
        feet = []
        steps = rollout(env, zero_action_policy(), env.reset(), 3,
                        observers=[lambda s: feet.append(s.diagnostics["foot_pos"].clone())])
        assert steps == 3 and torch.stack(feet).shape == (3, 2, 2, 4, 3)
        assert torch.equal(feet[0][0], feet[0][1])  # the same seed in both workers
    finally:
        env.close()
