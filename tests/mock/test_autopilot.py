"""The pure state machine flying the pure vehicle model: modes, arming, offboard, failsafe, auto-disarm."""

from __future__ import annotations

import math

import pytest
from pymavlink import mavutil

from sitl_mock.autopilot_types import ModeChange
from sitl_mock.geometry import euler_from_quat, quat_from_euler
from sitl_mock.land_detector import LandStage
from sitl_mock.px4_enums import FlightMode, LandedState, MavResult
from sitl_mock.setpoints import AttitudeTarget, PositionTarget

from .helpers import NAN, TICK_US, Flight, cmd, make_flight

ARM, SET_MODE, TAKEOFF, LAND, RTL, REPOSITION = 400, 176, 22, 21, 20, 192
HOVER_ATT = AttitudeTarget(7, (1.0, 0.0, 0.0, 0.0), (0.0, 0.0, 0.0), 0.5)


def velocity_target(vn: float, ve: float, vd: float) -> PositionTarget:
    return PositionTarget(1, 0b0000_1101_1100_0111 & ~0b0100_0000_0000, (NAN,) * 3, (vn, ve, vd),  # type: ignore[arg-type]
                          (NAN,) * 3, 0.0, NAN)  # type: ignore[arg-type]


def stream_attitude(target: AttitudeTarget):
    def each(f: Flight) -> None:
        if f.time_us % 20_000 == 0:  # 50 Hz, like a client
            f.ap.offer_attitude_target(target, f.time_us)
    return each


def test_that_it_boots_disarmed_in_hold_on_the_ground():
    f = make_flight()
    assert f.ap.mode is FlightMode.HOLD and not f.ap.armed
    assert f.ap.landed_state is LandedState.ON_GROUND
    assert f.ap.base_mode == 29  # PX4: CUSTOM_MODE | AUTO | GUIDED | STABILIZE in Hold


def test_that_base_mode_follows_px4s_control_mode_flags_for_every_mode():
    f = make_flight(air=True)
    assert f.ap.base_mode == 157  # Hold, armed
    for mode, flags in ((FlightMode.TAKEOFF, 29), (FlightMode.LAND, 29), (FlightMode.RTL, 29),
                        (FlightMode.MISSION, 29), (FlightMode.MANUAL, 81), (FlightMode.POSCTL, 81),
                        (FlightMode.ALTCTL, 81), (FlightMode.STABILIZED, 81), (FlightMode.ACRO, 65)):
        f.ap.mode = mode
        assert f.ap.base_mode == flags | 128, mode
    f.ap.mode = FlightMode.OFFBOARD
    assert f.ap.base_mode == 129  # no setpoint yet: no control flags
    f.ap.offer_attitude_target(HOVER_ATT, 0)
    assert f.ap.base_mode == 145  # attitude setpoints: STABILIZE
    f.ap.offer_attitude_target(AttitudeTarget(128, (1.0, 0.0, 0.0, 0.0), (0.0, 0.0, 0.0), 0.5), 0)
    assert f.ap.base_mode == 129  # body rates: no STABILIZE
    f.ap.offer_position_target(velocity_target(0.0, 0.0, 0.0), 0)
    assert f.ap.base_mode == 145


def test_that_every_mode_decodes_with_pymavlinks_independent_oracle():
    names = {FlightMode.HOLD: "LOITER", FlightMode.TAKEOFF: "TAKEOFF", FlightMode.LAND: "LAND",
             FlightMode.RTL: "RTL", FlightMode.OFFBOARD: "OFFBOARD", FlightMode.POSCTL: "POSCTL",
             FlightMode.ALTCTL: "ALTCTL", FlightMode.MANUAL: "MANUAL", FlightMode.MISSION: "MISSION",
             FlightMode.STABILIZED: "STABILIZED", FlightMode.ACRO: "ACRO"}
    for mode, name in names.items():
        assert mavutil.interpret_px4_mode(1 | 128, mode.custom_mode) == name


def test_that_takeoff_climbs_to_mis_takeoff_alt_then_holds():
    f = make_flight(MIS_TAKEOFF_ALT=3.0)
    # PX4 accepts Takeoff while disarmed (mode Takeoff) and takes off once armed.
    assert f.command(cmd(TAKEOFF)) is MavResult.ACCEPTED
    assert f.ap.mode is FlightMode.TAKEOFF and not f.ap.armed
    f.run(0.5)
    assert f.state.on_ground
    assert f.command(cmd(ARM, 1.0)) is MavResult.ACCEPTED
    f.run_until(lambda f: f.ap.mode is FlightMode.HOLD, 10.0)
    f.run(5.0)
    gear = f.ap.config.vehicle.gear_height_m
    assert f.state.height_m == pytest.approx(3.0 + gear, abs=0.1)  # 3 m above home, the resting point
    assert f.ap.landed_state is LandedState.IN_AIR
    texts = [getattr(e, "text", "") for e in f.events]
    assert "Takeoff detected" in texts and "Using default takeoff altitude: 3.0 m" in texts
    assert any(t.startswith("Takeoff to 3.0 m above home") for t in texts)


def test_that_a_takeoff_altitude_below_the_vehicle_is_clamped_and_ends_in_hold_then_disarms():
    # MAVProxy's "takeoff 3": param7 = 3 is AMSL (PX4), far below the vehicle at 488 m.
    f = make_flight(COM_DISARM_PRFLT=3.0)
    assert f.command(cmd(ARM, 1.0)) is MavResult.ACCEPTED
    assert f.command(cmd(TAKEOFF, NAN, NAN, NAN, NAN, NAN, NAN, 3.0)) is MavResult.ACCEPTED
    f.run(0.1)
    assert f.ap.mode is FlightMode.HOLD and f.ap.landed and f.state.on_ground
    texts = [getattr(e, "text", "") for e in f.events]
    assert "Already higher than takeoff altitude" in texts and "Takeoff detected" not in texts
    assert any(t.startswith("Takeoff to 0.0 m above home") for t in texts)
    t = f.run_until(lambda f: not f.ap.armed, 5.0)
    assert t == pytest.approx(3.0 - 0.1, abs=0.02) and f.state.on_ground  # COM_DISARM_PRFLT after arming
    assert f.touchdowns == 0


def test_that_land_descends_at_mpc_land_speed_and_disarms_after_com_disarm_land():
    f = make_flight(air=True, height_m=4.0, COM_DISARM_LAND=1.5)
    assert f.command(cmd(LAND)) is MavResult.ACCEPTED
    f.run(2.0)
    assert f.state.velocity_ned_m_s[2] == pytest.approx(0.7, abs=0.05)  # below MPC_LAND_ALT2 = 5 m
    assert f.ap.landed_state is LandedState.LANDING
    f.run_until(lambda f: f.state.on_ground, 10.0)
    t_landed = f.run_until(lambda f: f.ap.landed, 6.0)
    assert 0.3 < t_landed < 6.0
    stages = []
    t_disarm = f.run_until(lambda f: not f.ap.armed, 3.0, each=lambda f: stages.append(f.ap.land_stage))
    assert t_disarm == pytest.approx(1.5, abs=2 * TICK_US * 1e-6)
    assert f.ap.mode is FlightMode.HOLD  # after a landing disarm


def test_that_the_land_detector_waits_for_low_thrust_in_attitude_offboard():
    f = make_flight(air=True, height_m=1.0)
    f.ap.offer_attitude_target(AttitudeTarget(7, (1, 0, 0, 0), (0, 0, 0), 0.4), f.time_us)  # type: ignore[arg-type]
    assert f.command(cmd(SET_MODE, 1, 6, 0)) is MavResult.ACCEPTED
    f.run_until(lambda f: f.state.on_ground, 5.0, each=stream_attitude(AttitudeTarget(7, (1, 0, 0, 0), (0, 0, 0), 0.4)))  # type: ignore[arg-type]
    f.run(3.0, each=stream_attitude(AttitudeTarget(7, (1, 0, 0, 0), (0, 0, 0), 0.4)))  # type: ignore[arg-type]
    assert not f.ap.landed and f.ap.armed  # thrust 0.4 is above MPC_MANTHR_MIN + 0.01
    cut = AttitudeTarget(7, (1, 0, 0, 0), (0, 0, 0), 0.05)  # type: ignore[arg-type]
    t = f.run_until(lambda f: f.ap.landed, 3.0, each=stream_attitude(cut))
    assert t == pytest.approx(1.0, abs=0.05)  # LNDMC_TRIG_TIME through the three stages
    f.run_until(lambda f: not f.ap.armed, 2.5, each=stream_attitude(cut))


def test_that_offboard_is_refused_without_a_live_stream_and_accepted_with_one():
    # PX4 SITL (measured): ACCEPTED, but the mode stays where it was and a STATUSTEXT says why.
    f = make_flight(air=True)
    assert f.command(cmd(SET_MODE, 1, 6, 0)) is MavResult.ACCEPTED
    assert f.ap.mode is FlightMode.HOLD
    assert "Switching to Offboard is currently not available: no offboard signal" in [
        getattr(e, "text", "") for e in f.events]
    f.ap.offer_attitude_target(HOVER_ATT, f.time_us)
    f.run(1.2)  # the setpoint is older than COM_OF_LOSS_T now
    assert f.command(cmd(SET_MODE, 129, 6, 0)) is MavResult.ACCEPTED
    assert f.ap.mode is FlightMode.HOLD
    f.ap.offer_attitude_target(HOVER_ATT, f.time_us)
    assert f.command(cmd(SET_MODE, 129, 6, 0)) is MavResult.ACCEPTED
    assert f.ap.mode is FlightMode.OFFBOARD


@pytest.mark.parametrize(("action", "expected"), [
    # 0 Position, 1 Altitude, 2 Stabilized need RC: without it PX4's fallback chain ends in Return; so does
    # an out-of-range value (the switch's default is Position).
    (0, FlightMode.RTL), (1, FlightMode.RTL), (2, FlightMode.RTL), (3, FlightMode.RTL),
    (4, FlightMode.LAND), (5, FlightMode.HOLD), (42, FlightMode.RTL),
])
def test_that_offboard_loss_switches_to_com_obl_rc_act_within_com_of_loss_t_plus_a_health_check(action, expected):
    f = make_flight(air=True, COM_OF_LOSS_T=0.5)
    f.ap.params.set("COM_OBL_RC_ACT", action)  # as PARAM_SET stores it (42 is out of range: stored too)
    f.ap.offer_attitude_target(HOVER_ATT, f.time_us)
    assert f.command(cmd(SET_MODE, 1, 6, 0)) is MavResult.ACCEPTED
    f.run(1.0, each=stream_attitude(HOVER_ATT))
    last = f.ap.last_setpoint_us
    f.run_until(lambda f: f.ap.mode is not FlightMode.OFFBOARD, 1.0)
    assert f.ap.mode is expected
    assert f.ap.system_status == 5  # PX4: MAV_STATE_CRITICAL while a failsafe action runs
    f.command(cmd(SET_MODE, 1, 4, 3))  # the user takes over (Hold)
    assert f.ap.system_status == 4
    switch = next(e for e in f.ap.mode_log if e.reason == "offboard lost")
    # Commander notices the loss at its next 10 Hz health check.
    assert last is not None and 0.5e6 < switch.time_us - last <= 0.5e6 + 0.1e6 + TICK_US


def test_that_offboard_loss_with_land_action_lands_and_disarms():
    f = make_flight(air=True, height_m=3.0, COM_OBL_RC_ACT=4)
    f.ap.offer_attitude_target(HOVER_ATT, f.time_us)
    f.command(cmd(SET_MODE, 1, 6, 0))
    f.run(0.5, each=stream_attitude(HOVER_ATT))
    f.run_until(lambda f: not f.ap.armed, 20.0)
    assert f.state.on_ground and f.touchdowns == 1


@pytest.mark.parametrize(("bad", "reason"), [
    (AttitudeTarget(7, (NAN, 0.0, 0.0, 0.0), (0.0, 0.0, 0.0), 0.5), "quaternion not finite or zero"),
    (AttitudeTarget(7, (math.inf, 0.0, 0.0, 0.0), (0.0, 0.0, 0.0), 0.5), "quaternion not finite or zero"),
    (AttitudeTarget(7, (0.0, 0.0, 0.0, 0.0), (0.0, 0.0, 0.0), 0.5), "quaternion not finite or zero"),
    (AttitudeTarget(7, (2.0, 0.0, 0.0, 0.0), (0.0, 0.0, 0.0), 0.5), "quaternion not of unit norm"),
    (AttitudeTarget(7, (1.0, 0.0, 0.0, 0.0), (0.0, 0.0, 0.0), 1.5), "thrust above 1"),
    (AttitudeTarget(7, (1.0, 0.0, 0.0, 0.0), (0.0, 0.0, 0.0), -0.1), "thrust below 0"),
    (AttitudeTarget(7, (1.0, 0.0, 0.0, 0.0), (0.0, 0.0, 0.0), NAN), "thrust not finite"),
    (AttitudeTarget(128, (1.0, 0.0, 0.0, 0.0), (NAN, 0.0, 0.0), 0.5), "body rate not finite"),
])
def test_that_a_bad_attitude_setpoint_is_applied_as_px4_does_counted_and_reported(bad, reason):
    # PX4's mavlink_receiver checks no values: the setpoint keeps offboard alive and is applied (saturated
    # thrust, no attitude torque for a NaN attitude). The mock counts it and says so.
    f = make_flight(air=True, COM_OF_LOSS_T=0.5)
    f.ap.offer_attitude_target(HOVER_ATT, f.time_us)
    f.command(cmd(SET_MODE, 1, 6, 0))

    def each(f: Flight) -> None:
        assert f.ap.offer_attitude_target(bad, f.time_us)

    f.run(0.4, each=each)
    assert f.ap.mode is FlightMode.OFFBOARD
    assert f.ap.counters.bad_setpoints == 100 and f.ap.counters.rejected_setpoints == 0
    assert next(iter(f.ap.counters.bad_reasons)).startswith(reason)
    texts = [getattr(e, "text", "") for e in f.events if "bad setpoints" in getattr(e, "text", "")]
    assert texts == ["Offboard: 1 bad setpoints applied as PX4 would (" + next(iter(f.ap.counters.bad_reasons))
                     + ")"]
    summary = f.ap.counters.summary()
    assert summary["bad_setpoints_applied"] == 100


def test_that_full_thrust_from_thrust_above_one_climbs_and_a_nan_attitude_keeps_the_rates():
    f = make_flight(air=True)
    over = AttitudeTarget(7, (1.0, 0.0, 0.0, 0.0), (0.0, 0.0, 0.0), 1.5)
    f.ap.offer_attitude_target(over, f.time_us)
    f.command(cmd(SET_MODE, 1, 6, 0))
    f.run(1.0, each=stream_attitude(over))
    assert f.ap.mode is FlightMode.OFFBOARD and f.state.velocity_ned_m_s[2] < -3.0  # full thrust: climbing
    nan_q = AttitudeTarget(7, (NAN, NAN, NAN, NAN), (0.0, 0.0, 0.0), 0.5)
    att0 = euler_from_quat(f.state.attitude_q)
    f.run(1.0, each=stream_attitude(nan_q))
    att1 = euler_from_quat(f.state.attitude_q)
    assert f.ap.mode is FlightMode.OFFBOARD
    assert max(abs(a - b) for a, b in zip(att0, att1, strict=True)) < math.radians(2.0)


def test_that_an_attitude_target_with_nothing_to_track_is_rejected_and_does_not_refresh_the_timer():
    f = make_flight(air=True, COM_OF_LOSS_T=0.5)
    f.ap.offer_attitude_target(HOVER_ATT, f.time_us)
    f.command(cmd(SET_MODE, 1, 6, 0))
    last = f.ap.last_setpoint_us
    nothing = AttitudeTarget(128 | 1, (1.0, 0.0, 0.0, 0.0), (0.0, 0.0, 0.0), 0.5)  # no attitude, no roll rate

    def each(f: Flight) -> None:
        assert not f.ap.offer_attitude_target(nothing, f.time_us)

    f.run_until(lambda f: f.ap.mode is not FlightMode.OFFBOARD, 1.0, each=each)
    assert f.ap.last_setpoint_us == last
    assert f.ap.counters.rejected_setpoints > 100


def test_that_a_bad_position_setpoint_is_rejected():
    f = make_flight(air=True)
    nan_v = velocity_target(NAN, 0.0, 0.0)
    assert not f.ap.offer_position_target(nan_v, 0)
    assert not f.ap.offer_position_target(PositionTarget(7, 0, (0, 0, 0), (0, 0, 0), (0, 0, 0), 0, 0), 0)  # type: ignore[arg-type]
    assert f.ap.counters.rejected_setpoints == 2 and f.ap.last_setpoint_us is None


def test_that_velocity_offboard_tracks_the_velocity():
    f = make_flight(air=True)
    sp = velocity_target(1.0, -0.5, 0.0)
    f.ap.offer_position_target(sp, f.time_us)
    f.command(cmd(SET_MODE, 1, 6, 0))
    f.run(6.0, each=lambda f: f.ap.offer_position_target(sp, f.time_us))
    v = f.state.velocity_ned_m_s
    assert v[0] == pytest.approx(1.0, abs=0.05) and v[1] == pytest.approx(-0.5, abs=0.05)
    assert abs(v[2]) < 0.05


def test_that_attitude_offboard_tilts_the_vehicle_as_commanded():
    f = make_flight(air=True)
    sp = AttitudeTarget(7, quat_from_euler(0.0, math.radians(-5.0), 0.0), (0.0, 0.0, 0.0), 0.51)
    f.ap.offer_attitude_target(sp, f.time_us)
    f.command(cmd(SET_MODE, 1, 6, 0))
    f.run(2.0, each=stream_attitude(sp))
    assert f.state.velocity_ned_m_s[0] > 0.5  # nose down flies north


def test_that_disarming_in_the_air_needs_the_force_code():
    f = make_flight(air=True)
    assert f.command(cmd(ARM, 0.0)) is MavResult.TEMPORARILY_REJECTED
    assert f.ap.armed
    assert f.command(cmd(ARM, 0.0, 21196.0)) is MavResult.ACCEPTED
    assert not f.ap.armed


def test_that_modes_needing_a_pilot_or_a_mission_are_refused_and_unknown_commands_unsupported():
    # PX4 SITL: ACCEPTED, the mode stays Hold, and a STATUSTEXT says the mode is not available.
    f = make_flight()
    for main in (1, 2, 3, 5, 7):
        assert f.command(cmd(SET_MODE, 1, main, 0)) is MavResult.ACCEPTED
        assert f.ap.mode is FlightMode.HOLD
    assert f.command(cmd(SET_MODE, 1, 4, 4)) is MavResult.ACCEPTED
    texts = [getattr(e, "text", "") for e in f.events]
    assert "Switching to Position is currently not available: no manual control input" in texts
    assert "Switching to Mission is currently not available: no valid mission available" in texts
    assert f.command(cmd(SET_MODE, 1, 9, 0)) is MavResult.UNSUPPORTED
    assert f.command(cmd(31000)) is MavResult.UNSUPPORTED
    assert f.ap.mode is FlightMode.HOLD


def test_that_return_climbs_flies_home_and_lands():
    f = make_flight(air=True, height_m=5.0, RTL_RETURN_ALT=8.0)
    f.ap.config = type(f.ap.config)(f.ap.config.vehicle, f.ap.config.origin, (6.0, -4.0, 0.0))
    assert f.command(cmd(RTL)) is MavResult.ACCEPTED
    f.run_until(lambda f: not f.ap.armed, 40.0)
    p = f.state.position_ned_m
    assert math.hypot(p[0] - 6.0, p[1] + 4.0) < 0.3 and f.state.on_ground


def test_that_reposition_flies_to_the_global_point_in_hold():
    f = make_flight(air=True, height_m=5.0)
    lat, lon, _ = f.ap.config.origin.to_global((10.0, 5.0, 0.0))
    r = f.command(cmd(REPOSITION, -1, 1, 0, NAN, lat, lon, 7.0, frame=6))  # degrees: the codec scaled degE7
    assert r is MavResult.ACCEPTED and f.ap.mode is FlightMode.HOLD
    f.run(15.0)
    p = f.state.position_ned_m
    assert p[0] == pytest.approx(10.0, abs=0.2) and p[1] == pytest.approx(5.0, abs=0.2)
    assert p[2] == pytest.approx(-7.0 + f.ap.config.home_ned_m[2], abs=0.2)  # 7 m above home


def test_that_arming_without_takeoff_disarms_after_com_disarm_prflt():
    f = make_flight(COM_DISARM_PRFLT=2.0)
    f.command(cmd(ARM, 1.0))
    t = f.run_until(lambda f: not f.ap.armed, 3.0)
    assert t == pytest.approx(2.0, abs=0.01)
    assert [e.armed for e in f.events if isinstance(e, ModeChange)] == [False, True, False]  # boot, arm, disarm


def test_that_land_detector_stages_run_in_order():
    f = make_flight(air=True, height_m=1.0)
    f.command(cmd(LAND))
    seen: list[LandStage] = []
    f.run_until(lambda f: f.ap.landed, 15.0,
                each=lambda f: seen.append(f.ap.land_stage) if not seen or seen[-1] != f.ap.land_stage else None)
    assert seen == [LandStage.IN_AIR, LandStage.GROUND_CONTACT, LandStage.MAYBE_LANDED]


def test_that_body_rate_offboard_turns_at_the_commanded_rate():
    f = make_flight(air=True)
    sp = AttitudeTarget(128, (1.0, 0.0, 0.0, 0.0), (0.0, 0.0, 0.5), 0.5)  # attitude ignored: rates
    f.ap.offer_attitude_target(sp, f.time_us)
    f.command(cmd(SET_MODE, 1, 6, 0))
    f.run(1.0, each=stream_attitude(sp))
    assert f.state.rate_body_rad_s[2] == pytest.approx(0.5, abs=0.01)
    yaw0 = euler_from_quat(f.state.attitude_q)[2]
    f.run(1.0, each=stream_attitude(sp))
    assert euler_from_quat(f.state.attitude_q)[2] - yaw0 == pytest.approx(0.5, abs=0.02)


def test_that_position_offboard_flies_to_the_point_and_faces_the_yaw():
    f = make_flight(air=True, height_m=5.0)
    sp = PositionTarget(1, 0b1001_1111_1000, (3.0, -2.0, -6.0), (NAN,) * 3, (NAN,) * 3, 1.0, NAN)  # type: ignore[arg-type]
    assert f.ap.offer_position_target(sp, f.time_us)
    f.command(cmd(SET_MODE, 1, 6, 0))
    f.run(12.0, each=lambda f: f.ap.offer_position_target(sp, f.time_us))
    home = f.ap.config.home_ned_m  # LOCAL_NED setpoints are relative to home, the local frame's origin
    assert f.state.position_ned_m == pytest.approx((3.0 + home[0], -2.0 + home[1], -6.0 + home[2]), abs=0.1)
    assert euler_from_quat(f.state.attitude_q)[2] == pytest.approx(1.0, abs=0.02)


def test_that_a_second_flight_after_an_auto_disarm_works():
    f = make_flight(air=True, height_m=2.0)
    f.command(cmd(LAND))
    f.run_until(lambda f: not f.ap.armed, 20.0)
    assert f.command(cmd(ARM, 1.0)) is MavResult.ACCEPTED
    assert f.command(cmd(TAKEOFF)) is MavResult.ACCEPTED
    f.run_until(lambda f: f.ap.mode is FlightMode.HOLD and f.state.height_m > 2.3, 10.0)
    assert f.ap.armed and not f.ap.landed and f.touchdowns == 1
