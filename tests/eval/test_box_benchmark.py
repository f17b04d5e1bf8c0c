"""The box benchmark: the trial judge on hand-built traces, the Wilson interval, the batched benchmark."""

import math

import pytest
import torch

from parkour_torchrl.eval.box_benchmark import (
    FACE_MARGIN,
    TrialRecord,
    box_trial_outcome,
    success_interval,
)
from parkour_torchrl.robots import go2
from parkour_torchrl.terrain import make_box_course

COURSE = make_box_course(0.32)  # box x in [2.5, 3.5], y in [1.2, 2.8], top 0.32 m
GROUND, TOP = go2.FOOT_RADIUS, 0.32 + go2.FOOT_RADIUS
DT = 0.02


def _feet(x: float, z: float, *, front_z: float | None = None) -> torch.Tensor:
    """Four feet of a robot whose base is over (x, 2.0): front feet 0.2 m ahead, rear 0.2 m behind."""
    fz = z if front_z is None else front_z
    return torch.tensor([[x + 0.2, 1.9, fz], [x + 0.2, 2.1, fz], [x - 0.2, 1.9, z], [x - 0.2, 2.1, z]],
                        dtype=torch.float64)


def _trace(frames: list[torch.Tensor], contact: torch.Tensor | None = None):
    feet = torch.stack(frames)
    base = feet.mean(1) + torch.tensor([0.0, 0.0, 0.28], dtype=torch.float64)
    if contact is None:
        contact = torch.ones(len(frames), 4, dtype=torch.bool)
    return base, feet, contact


def _climb(approach: int = 10, scramble: int = 25, on_top: int = 10, after: int = 10) -> list[torch.Tensor]:
    """Walks up to the box, front feet on the face for ``scramble`` steps, on top, then beyond the far side."""
    frames = [_feet(1.0 + 1.2 * i / approach, GROUND) for i in range(approach)]           # to x = 2.2
    frames += [_feet(2.28, GROUND, front_z=0.15) for _ in range(scramble)]                 # front feet on the face
    frames += [_feet(3.0, TOP) for _ in range(on_top)]                                     # all four on top
    frames += [_feet(4.0 + 0.1 * i, GROUND) for i in range(after)]                         # down beyond x_max
    return frames


def _judge(trace, **kwargs):
    base, feet, contact = trace
    options = dict(fell=False, final_goal_reached=True, dt=DT, time_limit=20.0)
    options.update(kwargs)
    return _outcome(COURSE, base, feet, contact, **options)


def _outcome(course, base, feet, contact, *, fell, final_goal_reached, dt, time_limit):
    trial = TrialRecord(base, feet, contact, fell=fell, final_goal_reached=final_goal_reached)
    return box_trial_outcome(course, trial, dt=dt, time_limit=time_limit)


def test_a_climb_and_dismount_succeeds_and_times_the_scramble_from_the_face_contact():
    result = _judge(_trace(_climb(approach=10, scramble=25)))
    assert result["success"] and result["reached_top"] and not result["fell"]
    # first face contact at step 10, all four on top first at step 35
    assert result["scrambling_time"] == pytest.approx(25 * DT)
    assert result["time"] == pytest.approx(55 * DT)


def test_without_the_dismount_the_final_goal_or_with_a_fall_it_fails():
    climbed_only = _climb(after=0)
    result = _judge(_trace(climbed_only))
    assert not result["success"] and result["reached_top"] and result["scrambling_time"] == pytest.approx(25 * DT)
    assert not _judge(_trace(_climb()), final_goal_reached=False)["success"]
    fallen = _judge(_trace(_climb()), fell=True)
    assert not fallen["success"] and fallen["fell"] and fallen["reached_top"]


def test_feet_beyond_the_box_without_having_been_on_top_is_no_success():
    # e.g. walking around the box: never on top, so no scrambling time either
    frames = [_feet(1.0 + 0.1 * i, GROUND) for i in range(40)]
    frames = [f + torch.tensor([0.0, 1.5, 0.0], dtype=torch.float64) for f in frames]  # y 3.4-3.6: beside it
    result = _judge(_trace(frames))
    assert not result["success"] and not result["reached_top"] and result["scrambling_time"] is None


def test_three_feet_on_top_is_not_on_top():
    three_up = torch.cat([_feet(3.0, TOP)[:3], torch.tensor([[2.8, 2.1, GROUND + 0.1]], dtype=torch.float64)])
    result = _judge(_trace(_climb(after=0, on_top=0) + [three_up] * 5))
    assert not result["reached_top"] and result["scrambling_time"] is None and not result["success"]


def test_the_face_contact_needs_a_foot_in_contact_at_the_box_and_off_the_ground():
    steps_to_top = 35
    # front feet in the air at the face (no contact flag) for the first 20 scramble steps
    contact = torch.ones(45, 4, dtype=torch.bool)
    contact[10:30, :2] = False
    result = _judge(_trace(_climb(after=0), contact))
    assert result["scrambling_time"] == pytest.approx((steps_to_top - 30) * DT)
    # feet on the ground right in front of the face are not a face contact
    frames = [_feet(2.25 + FACE_MARGIN / 2, GROUND) for _ in range(10)] + [_feet(3.0, TOP)] * 5
    assert _judge(_trace(frames))["scrambling_time"] == pytest.approx(0.0)


def test_a_trace_longer_than_the_time_limit_or_of_the_wrong_shape_is_refused():
    base, feet, contact = _trace(_climb())
    with pytest.raises(ValueError, match="longer than time_limit"):
        _outcome(COURSE, base, feet, contact, fell=False, final_goal_reached=True, dt=DT, time_limit=0.5)
    with pytest.raises(ValueError, match="foot_pos must be"):
        _outcome(COURSE, base, feet[:, :3], contact, fell=False, final_goal_reached=True, dt=DT,
                          time_limit=20.0)
    with pytest.raises(ValueError, match="foot_contact must be"):
        _outcome(COURSE, base, feet, contact[:-1], fell=False, final_goal_reached=True, dt=DT,
                          time_limit=20.0)


def test_a_lower_box_is_judged_on_its_own_height():
    low = make_box_course(0.10)
    frames = [_feet(2.0, GROUND)] * 3 + [_feet(3.0, 0.10 + GROUND)] * 3 + [_feet(4.2, GROUND)] * 3
    base, feet, contact = _trace(frames)
    result = _outcome(low, base, feet, contact, fell=False, final_goal_reached=True, dt=DT, time_limit=1.0)
    assert result["success"]
    # the same trace is not on top of the 32 cm box
    assert not _outcome(COURSE, base, feet, contact, fell=False, final_goal_reached=True, dt=DT,
                                 time_limit=1.0)["reached_top"]


@pytest.mark.parametrize("successes, trials", [(0, 20), (3, 20), (10, 20), (20, 20), (1, 1)])
def test_the_wilson_interval_holds_the_rate_and_matches_the_closed_form(successes, trials):
    low, high = success_interval(successes, trials)
    p = successes / trials
    assert 0.0 <= low <= p <= high <= 1.0 and low < high
    z = 1.959963984540054
    if 0 < successes < trials:  # the Wilson centre, pulled from p towards 1/2
        assert (low + high) / 2 == pytest.approx((p + z * z / (2 * trials)) / (1 + z * z / trials))
    # the Wilson bounds solve |p - b| = z sqrt(b (1 - b) / n)
    for bound in (b for b in (low, high) if 0.0 < b < 1.0):
        assert abs(p - bound) == pytest.approx(z * math.sqrt(bound * (1 - bound) / trials))


def test_the_wilson_interval_narrows_with_trials_and_widens_with_confidence():
    assert success_interval(50, 100)[1] - success_interval(50, 100)[0] < success_interval(5, 10)[1] - success_interval(5, 10)[0]
    assert success_interval(5, 10, 0.99)[0] < success_interval(5, 10, 0.95)[0]
    for bad in ((-1, 10), (11, 10), (0, 0)):
        with pytest.raises(ValueError):
            success_interval(*bad)
    with pytest.raises(ValueError, match="confidence"):
        success_interval(1, 2, 1.0)


# --- the batched benchmark on ParkourEnv ------------------------------------------------

L = 4.8  # the action clip
TIPPING_ACTION = torch.tensor([0, L, -L, 0, L, -L, 0, -L, L, 0, -L, L])  # tips robots over within ~1 s


def _box_factory(trials=3, height=0.32, **env_kwargs):
    from torchrl.envs import TransformedEnv

    from parkour_torchrl.envs import ParkourEnv
    from parkour_torchrl.eval import box_env_kwargs
    from parkour_torchrl.modules.teacher import teacher_env_transforms

    kwargs = box_env_kwargs({"num_threads": 1, **env_kwargs}, height=height, trials=trials, time_limit=20.0)
    return lambda: TransformedEnv(ParkourEnv(seed=0, **kwargs), teacher_env_transforms(noise=True))


def test_box_env_kwargs_keep_the_runs_randomisation_and_put_every_env_on_the_course():
    from parkour_torchrl.errors import ConfigError
    from parkour_torchrl.eval import box_env_kwargs
    from parkour_torchrl.terrain.course import BoxCourse

    run = {"num_envs": 128, "terrain": {"num_rows": 4, "num_cols": 6}, "randomization": {"friction": [0.6, 2.0]},
           "spawn_yaw_range": 0.1, "random_initial_episode_length": True, "curriculum": {"max_init_level": 0}}
    kwargs = box_env_kwargs(run, height=0.2, trials=7, time_limit=12.0)
    assert kwargs["num_envs"] == 7 and isinstance(kwargs["terrain"], BoxCourse) and kwargs["terrain"].box_height == 0.2
    assert kwargs["randomization"] == run["randomization"] and kwargs["spawn_yaw_range"] == 0.1
    assert kwargs["episode_length_s"] == 12.0 and kwargs["random_initial_episode_length"] is False
    assert kwargs["curriculum"] is False and run["num_envs"] == 128  # the run's kwargs untouched
    with pytest.raises(ConfigError, match="^trials must be an integer >= 1, got 0"):
        box_env_kwargs(run, trials=0)
    with pytest.raises(ConfigError, match="^box_height must be above 0.042 m"):
        box_env_kwargs(run, height=0.03)


def test_standing_robots_neither_climb_nor_fall_and_seeded_runs_repeat():
    from parkour_torchrl.eval import run_box_benchmark, zero_action_policy

    runs = [run_box_benchmark(_box_factory(), zero_action_policy(), time_limit=0.6, seed=3) for _ in range(2)]
    result = runs[0]
    assert result["noise"] is True and result["box_height"] == 0.32 and len(result["trials"]) == 3
    for trial in result["trials"]:
        assert not trial["success"] and not trial["reached_top"] and not trial["fell"]
        assert trial["scrambling_time"] is None and trial["time"] == pytest.approx(0.6)
        assert not trial["past_box"] and not trial["around_box"]
        assert abs(trial["forward_distance"]) < 0.3  # settling from the reset joint noise: measured up to 0.14 m
    assert result["summary"]["successes"] == 0 and result["summary"]["interval"][0] == 0.0
    assert result["summary"]["past_box_fraction"] == 0.0
    assert runs[0]["trials"] == runs[1]["trials"]


def test_a_fall_ends_the_trial_there_and_fails_it():
    from parkour_torchrl.eval import run_box_benchmark

    def tip(td):
        td.set("action", TIPPING_ACTION.expand(*td.batch_size, 12).clone())
        return td

    result = run_box_benchmark(_box_factory(trials=4), tip, time_limit=2.0, noise=False)
    fallen = [t for t in result["trials"] if t["fell"]]
    assert fallen and all(not t["success"] and t["time"] < 2.0 for t in fallen)
    assert result["summary"]["fall_fraction"] == len(fallen) / 4


def test_an_env_off_the_box_course_is_refused():
    from parkour_torchrl.envs import ParkourEnv
    from parkour_torchrl.errors import ConfigError
    from parkour_torchrl.eval import run_box_benchmark, zero_action_policy

    flat = {"num_rows": 1, "num_cols": 1, "types": ["flat"], "weights": [1.0]}
    with pytest.raises(ConfigError, match="needs an env on make_box_course"):
        run_box_benchmark(lambda: ParkourEnv(1, terrain=flat, num_threads=1, seed=0), zero_action_policy(),
                          time_limit=0.1)


def test_the_margins_hold_for_a_simulated_go2_standing_on_the_box_and_in_front_of_it():
    # A Go2 put on the box top (and one left at the spawn point), standing on zero actions:
    # the judge must see the first on top from the simulated feet, the second not.
    from parkour_torchrl.envs import ParkourEnv
    from parkour_torchrl.envs.observations import foot_contact
    from parkour_torchrl.envs.state import StateReader
    from parkour_torchrl.eval import box_env_kwargs

    env = ParkourEnv(seed=0, **box_env_kwargs({"num_threads": 1, "reset_joint_noise": None}, trials=2))
    td = env.reset()
    base_index = env.indices.base_qpos
    env.sim.qpos[0, base_index] = 3.0        # the box's middle
    env.sim.qpos[0, base_index + 2] += 0.32  # on its top
    reader, raw = StateReader(env.indices), torch.zeros(2, 4, dtype=torch.bool)
    bases, feet, contacts = [], [], []
    for _ in range(25):
        td.set("action", torch.zeros(2, 12))
        td = env.step(td)["next"]
        state = reader.read(env.sim)
        raw, contact = foot_contact(state.foot_force, raw)
        bases.append(state.base_pos)
        feet.append(state.foot_pos)
        contacts.append(contact)
    base, feet, contact = torch.stack(bases, 1), torch.stack(feet, 1), torch.stack(contacts, 1)
    assert bool(contact[:, -1].all())  # standing on all four
    on_box = _outcome(COURSE, base[0], feet[0], contact[0], fell=False, final_goal_reached=False,
                               dt=env.dt, time_limit=1.0)
    at_spawn = _outcome(COURSE, base[1], feet[1], contact[1], fell=False, final_goal_reached=False,
                                 dt=env.dt, time_limit=1.0)
    assert on_box["reached_top"] and not on_box["success"]  # on top, but never down on the far side
    assert not at_spawn["reached_top"] and at_spawn["scrambling_time"] is None
    env.close()
