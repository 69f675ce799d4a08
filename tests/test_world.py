"""Real-physics tests of the headless simulation API (app/sim/world.py); no mocks."""

from __future__ import annotations

import math

import numpy as np
import pytest

from app import geometry as G
from app.model import dimensions as D
from app.model import scene
from app.sim.batch import apply_commands, step_worlds
from app.sim.lowlevel import FirmwareBatch, LowLevelConfig
from app.sim.world import CONTROL_DT, SimConfig, World

STRAIGHT = (0.5, 0.0, 0.5, 0.0, 0.0)
STOP = (0.0, 0.0, 0.0, 0.0, 0.0)


def run(world: World, command, seconds: float):
    """Step ``command`` for ``seconds``; returns the list of states after each step."""
    out = []
    for _ in range(round(seconds / CONTROL_DT)):
        world.step(command)
        out.append(world.state())
    return out


def midpoint(s) -> np.ndarray:
    return 0.5 * (s.ego[:2] + s.follower[:2])


def payload_in_pair_frame(s) -> np.ndarray:
    """Payload (x, y) relative to the robots' midpoint, in the frame of the ego-follower
    line (x from follower to ego)."""
    mid = midpoint(s)
    chord = math.atan2(s.ego[1] - s.follower[1], s.ego[0] - s.follower[0])
    return G.relative([mid[0], mid[1], chord], s.planar("payload"))[:2]


def robots_qpos(world: World) -> np.ndarray:
    """Every qpos entry except the payload's free joint."""
    a = world.model.jnt_qposadr[world.model.joint("payload").id]
    return np.delete(world.data.qpos.copy(), np.arange(a, a + 7))


# ------------------------------------------------------------------------- driving
def test_straight_drive_carries_payload():
    world = World()
    s0 = world.state()
    seconds, v = 10.0, 0.5
    states = run(world, STRAIGHT, seconds)
    s = states[-1]
    a = LowLevelConfig().max_accel
    expected = v * seconds - v * v / (2 * a)  # travel less what the ramp-up loses

    # The payload stays at the midpoint between the robots the whole way.
    off = max(float(np.linalg.norm(st.payload[:2] - midpoint(st))) for st in states)
    assert off < 0.05, f"payload strayed {off:.3f} m from the robots' midpoint"

    travel = {name: float(getattr(s, name)[0] - getattr(s0, name)[0])
              for name in ("ego", "follower", "payload")}
    for name, d in travel.items():
        assert abs(d - expected) < 0.05, (
            f"{name} travelled {d:.3f} m in {seconds} s at {v} m/s; expected {expected:.3f} m "
            f"(ramp at {a} m/s^2); all: {travel}")
    drift = max(abs(float(G.wrap_angle(st.payload[5] - s0.payload[5]))) for st in states)
    assert math.degrees(drift) < 2.0, f"payload yaw drifted {math.degrees(drift):.2f} deg"
    assert s.payload_on == {"ego": True, "follower": True} and not s.dropped


def test_formation_turns_with_relative_twist():
    """The ego drives an arc; the follower heads for the ego (a tractor-trailer law in its own
    body frame), commanded as a relative twist through the adjoint. The pair turns by more
    than 45 degrees and the payload stays on and follows the heading of the pair."""
    world = World()
    v, w = 0.3, 0.3
    spacing = world.config.spacing
    start_yaw = world.state().payload[5]
    worst = 0.0
    for _ in range(round(6.0 / CONTROL_DT)):
        s = world.state()
        ego, fol = s.planar("ego"), s.planar("follower")
        t_fe = G.relative(fol, ego)
        bearing = math.atan2(t_fe[1], t_fe[0])
        w_f = max(-1.0, min(1.0, 3.0 * bearing))
        v_f = v * math.cos(bearing) + (math.hypot(t_fe[0], t_fe[1]) - spacing)
        rel = G.relative_twist(G.relative(ego, fol), [v_f, 0.0, w_f])
        info = world.step([v, w, *rel])
        assert info.physics_error is None
        # The world converts the relative twist back to the body twist we meant.
        assert abs(info.dropped_lateral) < 1e-9
        s = world.state()
        assert not s.dropped
        chord = math.atan2(s.ego[1] - s.follower[1], s.ego[0] - s.follower[0])
        worst = max(worst, abs(float(G.wrap_angle(s.payload[5] - chord))))
    s = world.state()
    turned = float(G.wrap_angle(s.payload[5] - start_yaw))
    assert turned > math.radians(45), f"payload turned only {math.degrees(turned):.1f} deg"
    assert s.ego[5] > math.radians(45) and s.follower[5] > math.radians(45)
    assert worst < 0.1, f"payload yaw off the pair's heading by up to {worst:.3f} rad"
    assert s.payload_on == {"ego": True, "follower": True}
    assert np.linalg.norm(s.payload[:2] - midpoint(s)) < 0.05


def _braking_slide(payload_friction: float) -> float:
    world = World(SimConfig(payload_friction=payload_friction))
    run(world, STRAIGHT, 2.0)  # steady 0.5 m/s
    s = world.state()
    assert abs(s.body_twists[0, 0] - 0.5) < 1e-9
    before = payload_in_pair_frame(s)
    run(world, STOP, 1.0)  # the ramp stops the robots in 0.25 s
    s = world.state()
    assert not s.dropped
    return float(np.linalg.norm(payload_in_pair_frame(s) - before))


def test_hard_braking_slides_payload_on_slippery_bars():
    slide = _braking_slide(0.05)
    assert slide > 0.1, f"payload slid only {slide:.3f} m at payload friction 0.05"


def test_hard_braking_keeps_payload_at_default_friction():
    slide = _braking_slide(scene.PAYLOAD_FRICTION)
    assert slide < 0.01, f"payload slid {slide:.4f} m at the default payload friction"


# -------------------------------------------------------------------------- bumps
def _bump_run(height: str, kind: str, levelling: bool) -> dict:
    world = World(SimConfig(height=height, roll_levelling=levelling))
    bump_x = world.state().ego[0] + 0.5
    if kind == "full":
        world.add_bump(bump_x, 0.0, 0.0, height=0.03, length=1.5)
    else:  # under the left wheels only
        world.add_bump(bump_x, D.TRACK_WIDTH / 2, 0.0, height=0.03, length=0.3)
    z0 = max(world.state().ego[2], world.state().follower[2])
    rolls, peak_z, dropped = [], 0.0, False
    for s in run(world, (0.3, 0.0, 0.3, 0.0, 0.0), 7.0):
        rolls.append(max(abs(s.ego[3]), abs(s.follower[3])))
        peak_z = max(peak_z, s.ego[2] - z0, s.follower[2] - z0)
        dropped |= s.dropped
    s = world.state()
    return dict(peak_roll=max(rolls), rms_roll=float(np.sqrt(np.mean(np.square(rolls)))),
                peak_z=peak_z, dropped=dropped, on=s.payload_on, follower_x=s.follower[0],
                bump_x=bump_x)


@pytest.mark.parametrize("height", ["max", "mid"])
@pytest.mark.parametrize("kind", ["full", "left"])
def test_bump_crossing(height, kind):
    on = _bump_run(height, kind, True)
    off = _bump_run(height, kind, False)
    for label, r in (("levelling on", on), ("levelling off", off)):
        assert r["follower_x"] > r["bump_x"] + 0.4, f"{label}: follower did not cross: {r}"
        if kind == "full":  # both wheels up: the base rises by about the bump height
            assert r["peak_z"] > 0.02, f"{label}: never climbed the bump: {r}"
        assert r["peak_roll"] < 0.3, f"{label}: robot tipped: {r}"
        assert not r["dropped"], f"{label}: payload dropped: {r}"
        assert r["on"] == {"ego": True, "follower": True}, f"{label}: payload off: {r}"
    if kind == "left":
        # One-sided bump: the base tilts by about atan(0.03 / track) without levelling.
        assert off["peak_roll"] > 0.03, off
        assert on["rms_roll"] <= 0.6 * off["rms_roll"], (
            f"roll levelling: RMS roll {on['rms_roll']:.4f} rad on vs "
            f"{off['rms_roll']:.4f} rad off")
        assert on["peak_roll"] <= 0.8 * off["peak_roll"], (on, off)


@pytest.mark.parametrize("payload", ["S1", "S2"])
def test_the_levelling_does_not_rock_the_pair_off_a_skewed_bump(payload):
    """Regression: the roll levelling (then 0.6 of the roll per period behind a low-pass)
    rocked the base at 2-3 Hz once a skewed bump started it, and the classical baseline
    lost both of these episodes by the robots' distance (0.498 m)."""
    from app.evaluate import make_controller, run_episode
    from app.paths import TrackedPath, straight

    path = TrackedPath(straight(3.0, 0.005), "skewed_bump")
    r = run_episode(path, make_controller("baseline", path), payload, "max",
                    [(1.2, 0.03, 0.2)])
    assert r["completed"] and not r["dropped"], r
    assert r["cte_max"] < 0.05 and r["robot_distance_min"] > 0.51, r


# ------------------------------------------------------------------------ leg height
@pytest.mark.parametrize("start,target", [("max", D.LEG_MID), ("mid", D.LEG_MAX)])
def test_leg_height_change_settles(start, target):
    world = World(SimConfig(height=start))
    run(world, STOP, 0.5)
    world.set_leg_height(target)
    states = run(world, STOP, 1.5)
    assert not any(s.dropped for s in states), "payload dropped during the height change"
    errors = [float(np.abs(s.leg_lengths - target).max()) for s in states]
    settled = max(errors[round(1.0 / CONTROL_DT) - 1:])
    assert settled < 0.005, (
        f"{start} -> {target} m: leg length off by up to {settled * 1000:.1f} mm from 1 s to "
        f"1.5 s after the command (at 1 s: {errors[49] * 1000:.1f} mm)")


# ------------------------------------------------------------------------ bad input
def _world() -> World:
    return World()


BAD_INPUTS = [
    ("ground_friction", lambda: _world().set_ground_friction(-1)),
    ("payload_friction", lambda: _world().set_payload_friction(float("nan"))),
    ("payload_friction", lambda: SimConfig(payload_friction=-0.1).validate()),
    ("payload_friction", lambda: World(SimConfig(payload_friction=-0.1))),
    ("ground_friction", lambda: World(SimConfig(ground_friction=0.0))),
    ("height", lambda: _world().set_leg_height(0.5)),
    ("height", lambda: World(SimConfig(height=0.05))),
    ("height", lambda: World(SimConfig(height="tall"))),
    ("command", lambda: _world().step([float("nan"), 0, 0, 0, 0])),
    ("command", lambda: _world().step([0, 0, float("inf"), 0, 0])),
    ("command", lambda: _world().step([0, 0, 0])),
    ("ego_twist", lambda: _world().step(ego_twist=(float("inf"), 0))),
    ("follower_twist", lambda: _world().step(ego_twist=(0, 0),
                                             follower_twist=(0, float("nan")))),
    ("payload", lambda: World(SimConfig(payload="S9"))),
    ("payload", lambda: _world().set_payload("S9")),
]


@pytest.mark.parametrize("name,call", BAD_INPUTS,
                         ids=[f"{i}-{n}" for i, (n, _) in enumerate(BAD_INPUTS)])
def test_bad_input_names_the_parameter(name, call):
    with pytest.raises(ValueError, match=name):
        call()


def test_bad_input_leaves_world_usable():
    world = World()
    run(world, STRAIGHT, 0.2)
    before = world.data.qpos.copy()
    with pytest.raises(ValueError):
        world.step([float("nan")] * 5)
    np.testing.assert_array_equal(world.data.qpos, before)
    assert world.step(STRAIGHT).physics_error is None


# ------------------------------------------------------------------------ NaN handling
def _corrupt_qvel(world):
    world.data.qvel[:] = 1e30


def _corrupt_qpos(world):
    world.data.qpos[:] = np.nan


def _corrupt_force(world):
    world.data.qfrc_applied[:] = 1e30  # qacc blows up


@pytest.mark.parametrize("corrupt", [_corrupt_qvel, _corrupt_qpos, _corrupt_force],
                         ids=["qvel", "qpos", "qacc"])
def test_physics_error_resets_to_finite_state(corrupt):
    config = SimConfig(height="mid")
    world = World(config)
    run(world, STRAIGHT, 0.5)
    corrupt(world)
    info = world.step(STRAIGHT)
    assert isinstance(info.physics_error, str) and info.physics_error
    s = world.state()
    fresh = World(config).state()
    for name in ("ego", "follower", "payload", "wheel_speeds", "leg_lengths", "body_twists"):
        value = getattr(s, name)
        assert np.all(np.isfinite(value)), f"{name} not finite after a physics error"
        np.testing.assert_array_equal(value, getattr(fresh, name), err_msg=name)
    assert s.time == fresh.time
    assert s.payload_on == fresh.payload_on and not s.dropped
    assert np.all(np.isfinite(world.data.qpos)) and np.all(np.isfinite(world.data.qvel))
    # It carries on as a fresh world does.
    other = World(config)
    info = world.step(STRAIGHT)
    other.step(STRAIGHT)
    assert info.physics_error is None
    np.testing.assert_array_equal(world.data.qpos, other.data.qpos)


# --------------------------------------------------------------------- determinism
def _scripted_run(world: World) -> list[np.ndarray]:
    rng = np.random.default_rng(7)
    out = []
    for i in range(150):
        if i == 40:
            world.add_bump(1.0, 0.1, 0.2, height=0.02, length=0.5)
        if i == 70:
            world.set_payload_friction(0.4)
            world.set_ground_friction(0.7)
        if i == 100:
            world.set_payload(mass=2.1)
        world.step(rng.uniform(-0.5, 0.5, 5) + np.array([0.3, 0, 0.3, 0, 0]))
        out.append(np.concatenate([world.data.qpos, world.data.qvel]))
    return out


def test_determinism_bit_identical():
    config = SimConfig(payload_friction=0.5, height=0.2, actuator_delay=0.01)
    a, b = _scripted_run(World(config)), _scripted_run(World(config))
    for i, (x, y) in enumerate(zip(a, b, strict=True)):
        np.testing.assert_array_equal(x, y, err_msg=f"step {i}")


def test_reset_is_deterministic():
    world = World()
    first = _scripted_run(world)
    world.clear_bumps()
    world.reset(SimConfig())
    again = _scripted_run(world)
    np.testing.assert_array_equal(first[-1], again[-1])


def test_disturbances_edit_model_and_keep_state():
    world = World()
    m, d = world.model, world.data
    run(world, STRAIGHT, 1.0)
    ground = m.geom("ground").id
    payload = m.geom("payload").id

    def snapshot():
        return d.qpos.copy(), d.qvel.copy()

    qpos, qvel = snapshot()
    world.set_ground_friction(0.5)
    world.set_payload_friction(0.3)
    bump = world.add_bump(3.0, 0.2, 0.0, height=0.03, length=0.7)
    np.testing.assert_array_equal(d.qpos, qpos)
    np.testing.assert_array_equal(d.qvel, qvel)
    assert m.geom_friction[ground, 0] == 0.5
    assert m.geom_friction[m.geom(f"bump{bump}").id, 0] == 0.5
    assert m.geom_friction[payload, 0] == 0.3
    mid = m.body_mocapid[m.body(f"bump{bump}").id]
    np.testing.assert_allclose(d.mocap_pos[mid][:2], [3.0, 0.2])
    assert d.mocap_pos[mid][2] + scene.BUMP_RADIUS == pytest.approx(0.03)
    assert m.geom_size[m.geom(f"bump{bump}").id, 1] == pytest.approx(0.35)
    assert world.config.ground_friction == 0.5 and world.config.payload_friction == 0.3

    # The new frictions are the ones the contacts use (looked at over a few periods).
    wheels = {m.geom(f"{r}/wheel_{s}").id for r in ("ego", "follower")
              for s in ("left", "right")}
    seen = {"ground": False, "payload": False}
    for _ in range(10):
        world.step(STRAIGHT)
        for c in d.contact[: d.ncon]:
            g = set(c.geom.tolist())
            if ground in g and g & wheels:
                assert c.friction[0] == pytest.approx(0.5)
                seen["ground"] = True
            if payload in g:
                assert c.friction[0] == pytest.approx(0.3)
                seen["payload"] = True
    assert all(seen.values()), seen

    qpos, qvel = snapshot()
    world.set_payload(mass=2.5)
    np.testing.assert_array_equal(d.qpos, qpos)
    np.testing.assert_array_equal(d.qvel, qvel)
    world.remove_bump(bump)
    assert d.mocap_pos[mid][2] < -1.0
    np.testing.assert_array_equal(d.qpos, qpos)
    assert world.step(STRAIGHT).physics_error is None


def test_set_payload_s2_while_running():
    world = World()
    m = world.model
    run(world, STRAIGHT, 1.0)
    body, geom = m.body("payload").id, m.geom("payload").id
    bottom = world.state().payload[2] - m.geom_size[geom, 2]
    robots = robots_qpos(world)
    spec = world.set_payload("S2")
    assert spec.name == "S2" and world.config.payload == "S2"
    s = world.state()
    assert s.payload[2] - m.geom_size[geom, 2] == pytest.approx(bottom, abs=1e-9)
    np.testing.assert_array_equal(robots_qpos(world), robots)
    np.testing.assert_allclose(m.geom_size[geom], np.array(scene.PAYLOADS["S2"].size) / 2)
    assert m.body_mass[body] == pytest.approx(scene.PAYLOADS["S2"].mass)
    np.testing.assert_allclose(m.body_inertia[body],
                               scene.box_inertia(2.0, scene.PAYLOADS["S2"].size))
    states = run(world, STRAIGHT, 2.0)
    assert not any(st.dropped for st in states)
    s = states[-1]
    assert s.payload_on == {"ego": True, "follower": True}
    assert np.linalg.norm(s.payload[:2] - midpoint(s)) < 0.05
    # Resting on the bars: the bottom face sits at the bar tops.
    bar_top = np.mean([s.ego[2], s.follower[2]]) + D.BAR_TOP_Z
    assert s.payload[2] - m.geom_size[geom, 2] == pytest.approx(bar_top, abs=0.01)

    world.set_payload(size=(1.2, 0.1, 0.05), mass=3.0)
    assert m.body_mass[body] == pytest.approx(3.0)
    np.testing.assert_allclose(m.geom_size[geom], [0.6, 0.05, 0.025])
    assert world.config.payload_size == (1.2, 0.1, 0.05)
    assert world.config.payload_mass == 3.0
    s = run(world, STRAIGHT, 1.0)[-1]
    assert s.payload_on == {"ego": True, "follower": True} and not s.dropped


# ------------------------------------------------------------------ actuator delay
def test_actuator_delay_takes_effect_later():
    prompt, late = World(SimConfig(actuator_delay=0.0)), World(SimConfig(actuator_delay=0.02))
    np.testing.assert_array_equal(prompt.data.qpos, late.data.qpos)
    wheel = prompt._wheel_dadr[0, 0]
    speeds_prompt, speeds_late = [], []
    for _ in range(10):
        prompt.step(STRAIGHT)
        late.step(STRAIGHT)
        speeds_prompt.append(float(prompt.data.qvel[wheel]))
        speeds_late.append(float(late.data.qvel[wheel]))
    assert not np.array_equal(prompt.data.qpos, late.data.qpos)
    # The delayed wheel lags: slower all through the ramp-up.
    assert all(a > b for a, b in zip(speeds_prompt[:8], speeds_late[:8], strict=True)), (
        speeds_prompt, speeds_late)
    # After one period the delayed world has run on the old (zero) command only.
    assert abs(speeds_late[0]) < 0.3 * abs(speeds_prompt[0])
    s_p, s_l = run(prompt, STRAIGHT, 2.0)[-1], run(late, STRAIGHT, 2.0)[-1]
    assert s_l.ego[0] < s_p.ego[0]
    assert not s_l.dropped and s_l.payload_on == {"ego": True, "follower": True}


def test_reset_into_a_lighter_payload_stays_stable():
    """Regression: the payload's derived constants (invweight0) must follow a mass change,
    or a reused world with a lighter payload blew up within a second."""
    config = SimConfig(payload_size=(1.7747, 0.1286, 0.0587), payload_mass=1.085,
                       payload_friction=0.543, height=0.1957,
                       start=(12.03, 0.092, 0.177), ego_offset=(0.023, -0.030),
                       follower_offset=(-0.003, 0.015), actuator_delay=0.005)
    world = World(SimConfig(seed=5))
    world.reset(config)
    for _ in range(150):
        assert world.step([0.3, 0.0, 0.3, 0.0, 0.0]).physics_error is None
    assert not world.state().dropped


@pytest.mark.parametrize("start", ["max", "mid"])
def test_leg_height_changes_to_any_height_stay_stable(start):
    """Regression: the leg gains must follow the ramped leg, not jump to the target's."""
    for target in (0.16, 0.2, 0.23, 0.25):
        world = World(SimConfig(height=start))
        world.set_leg_height(target, "ego")
        for _ in range(75):
            assert world.step(np.zeros(5)).physics_error is None
        assert abs(world.state().leg_lengths[0] - target).max() < 0.005


def _hanging_leg_blowups(model) -> int:
    """Lift the follower clear of the ground and step its left leg's servo targets over
    the whole range, as the roll levelling does with a wheel lifted by a bump; count the
    cases MuJoCo flags unstable (a huge acceleration) within 0.3 s."""
    import mujoco

    rest = World().data
    z = model.jnt_qposadr[model.joint("follower/z").id]
    acts = [model.actuator(f"follower/{j}_left").id for j in ("hip", "knee")]
    blowups = 0
    for hip in np.linspace(-1.0, 2.0, 7):
        for knee in np.linspace(-3.5, 1.5, 7):
            data = mujoco.MjData(model)
            data.qpos[:], data.ctrl[:] = rest.qpos, rest.ctrl
            data.qpos[z] += 0.5
            data.ctrl[acts] = hip, knee
            for _ in range(60):
                mujoco.mj_step(model, data)
                if data.warning[mujoco.mjtWarning.mjWARN_BADQACC].number:
                    blowups += 1
                    break
    return blowups


def test_a_leg_in_the_air_stays_stable():
    """Regression: a wheel lifted off the ground left a leg mode of almost no inertia, and
    its saturated servo blew the physics up (qvel 1.8e3 within 20 ms; a policy on a bump).
    The motors' rotor inertia (armature) on hip and knee is what holds it."""
    model = World().model
    legs = [model.jnt_dofadr[model.joint(f"{r}/{j}_{s}").id]
            for r in scene.ROBOTS for j in ("hip", "knee") for s in ("left", "right")]
    assert np.all(model.dof_armature[legs] == scene.LEG_ARMATURE)
    assert _hanging_leg_blowups(model) == 0
    model.dof_armature[legs] = 0.0  # the check itself catches the instability
    assert _hanging_leg_blowups(model) > 0


def test_the_mouse_spring_belongs_to_the_world():
    world = World()
    m, d = world.model, world.data
    payload = m.body("payload").id
    p = world.state().payload[:3]
    world.grab("payload", p)
    world.pull(p + [0.0, 0.3, 0.0])
    world.step(STOP)
    assert d.xfrc_applied[payload, 1] > 10.0
    assert np.count_nonzero(np.abs(d.xfrc_applied).sum(axis=1)) == 1  # only the payload
    for _ in range(25):
        world.step(STOP)
    assert world.state().payload[1] > p[1] + 0.01  # pulled towards the target
    world.release()
    assert world.spring is None and not d.xfrc_applied.any()
    with pytest.raises(ValueError, match="unknown body"):
        world.grab("ground", p)
    world.grab("ego", world.state().ego[:3])
    world.reset()
    assert world.spring is None and not world.data.xfrc_applied.any()


# ------------------------------------------------------------------ batched stepping
BATCH_CONFIGS = [SimConfig(seed=1), SimConfig(height=0.2, actuator_delay=0.01, seed=2),
                 SimConfig(height="mid", follower_height=0.18, roll_levelling=False,
                           actuator_delay=0.02, seed=3)]


def _batch_and_alone():
    fw = FirmwareBatch(2 * len(BATCH_CONFIGS), CONTROL_DT)
    batch = [World(c, firmware=fw, index=i) for i, c in enumerate(BATCH_CONFIGS)]
    return batch, [World(c) for c in BATCH_CONFIGS]


def _same(a: World, b: World, msg: str) -> None:
    np.testing.assert_array_equal(a.data.qpos, b.data.qpos, err_msg=msg)
    np.testing.assert_array_equal(a.data.qvel, b.data.qvel, err_msg=msg)
    np.testing.assert_array_equal(a.data.ctrl, b.data.ctrl, err_msg=msg)
    np.testing.assert_array_equal(a.state().body_twists, b.state().body_twists, err_msg=msg)
    np.testing.assert_array_equal(a.model.actuator_gainprm, b.model.actuator_gainprm,
                                  err_msg=msg)


@pytest.mark.parametrize("conversion", ["adjoint", "paper_node"])
def test_batched_stepping_is_single_world_stepping(conversion):
    """Worlds on one firmware batch (a training worker's), stepped together, follow the
    same worlds stepped alone bit for bit: leg height changes (gain scheduling), a bump
    under one side (roll levelling), actuator delays and a physics reset."""
    batch, alone = _batch_and_alone()
    for w in batch + alone:
        w.add_bump(1.0, 0.15, 0.0, height=0.03, length=0.4)
    rng = np.random.default_rng(4)
    for i in range(120):
        if i == 20:
            for w in (batch[0], alone[0], batch[2], alone[2]):
                w.set_leg_height(0.16, "ego")
        if i == 60:
            for w in (batch[1], alone[1]):
                w.set_leg_height(0.25, "both")
        if i == 90:  # world 1 blows up and is reset, alone and in the batch
            for w in (batch[1], alone[1]):
                w.data.qvel[:] = np.nan
        cmd = rng.normal([0.4, 0.0, 0.4, 0.0, 0.0], 0.3, (len(batch), 5))
        errors, qpos = step_worlds(batch, cmd, conversion)
        want = [w.step(c, follower_conversion=conversion).physics_error
                for w, c in zip(alone, cmd, strict=True)]
        assert errors == want
        assert (errors[1] is not None) == (i == 90)
        for j, (a, b) in enumerate(zip(batch, alone, strict=True)):
            _same(a, b, f"step {i}, world {j}")
            np.testing.assert_array_equal(qpos[j], b.data.qpos)
            np.testing.assert_array_equal(a.planar_poses(), b.planar_poses())
    assert abs(alone[0].firmware[0].level_diff) > 0.005  # the bump tilted the ego
    assert alone[2].firmware[0].level_diff == 0.0  # no levelling in world 2


def test_batched_apply_command_is_single_world_apply_command():
    """What the Warp backend uses: the firmware's targets and the previous ones."""
    batch, alone = _batch_and_alone()
    rng = np.random.default_rng(5)
    for _ in range(3):
        cmd = rng.normal(0.3, 0.3, (len(batch), 5))
        lateral = apply_commands(batch, cmd, "adjoint")
        assert lateral.tolist() == [w.apply_command(c) for w, c in zip(alone, cmd, strict=True)]
        for a, b in zip(batch, alone, strict=True):
            np.testing.assert_array_equal(a._ctrl_prev, b._ctrl_prev)
            _same(a, b, "apply")
    with pytest.raises(ValueError, match="commands"):
        apply_commands(batch, np.zeros((2, 5)))
    with pytest.raises(ValueError, match="commands"):
        step_worlds(batch, np.full((3, 5), np.nan))
