"""Labels derived by hand from the paper's equations (section 4, PROTOCOL.md section 2)."""
import math

import numpy as np
import pytest

from dbfly.deliberation import RELEASE, PAPER, label_episode
from dbfly.deliberation.corridor import corridor_position, corridor_state, in_corridor_interval
from dbfly.deliberation.decision_chain import target_direction
from dbfly.vocab import CORRIDOR_STATES, DIRECTIONS, DIRECTION_CODE
from helpers import episode_from_waypoints, increments, line

FAR = (100.0, 0.0, 20.0)  # far ahead, below: never near, never in the down cone at t=0


def first(ep, **kw):
    return label_episode(ep, **kw)[0]


# --- maneuver decision (eq. 6-9) and the action-induced diagnosis --------------------------
@pytest.mark.parametrize(
    "waypoints, action, diagnosis",
    [
        (line((1, 0, 0)), "forward", "forward_progress"),  # dx_K=5, theta=0, mu_z=0
        (line((1, 0, 0.5)), "forward_down", "vertical_realign"),  # mu=(1,0,.5): eq. 9 holds; |dx_K|=5>=eps_s
        (line((1, 0, 0.25)), "forward", "forward_progress"),  # mu_z = 0.25 is not > eps_muz
        (line((0.5, 0, 0.5)), "forward", "forward_progress"),  # mu_x = 0.5 is not > eps_mux
        (line((1, -1, 0)), "forward_left", "lateral_realign_left"),  # theta = -45deg < -30deg
        (line((1, 1, 0)), "forward_right", "lateral_realign_right"),
        (line((1, -0.5, 0)), "forward", "forward_progress"),  # theta = -26.6deg, inside +-30deg
        (line((0, 0, 1)), "descend", "vertical_realign"),  # dz_K=5 > eps_d, dx_K=0 < eps_s
        (line((0.39, 0, 1)), "descend", "vertical_realign"),  # dx_K=1.95 < eps_s=2 still downward
        (line((0, -0.1, 1)), "align_left_down", "lateral_realign_left"),  # dy_K=-0.5 < -eps_l
        (line((0, 0.1, 1)), "align_right_down", "lateral_realign_right"),
        (line((0, -0.05, 1)), "descend", "vertical_realign"),  # dy_K=-0.25 is not < -eps_l
        (line((0.41, 0, 1)), "forward", "forward_progress"),  # dx_K=2.05 >= eps_s: not downward; mu_x=.41 < eps_mux
    ],
)
def test_maneuver_and_action_diagnosis(waypoints, action, diagnosis):
    r = first(episode_from_waypoints(waypoints, FAR))
    assert (r["action"], r["diagnosis"], r["excluded"], r["stop"]) == (action, diagnosis, None, False)


@pytest.mark.parametrize("deg, action", [(20, "forward"), (-20, "forward"), (35, "forward_right"), (-35, "forward_left")])
def test_release_keeps_the_maneuver_split_at_30_degrees(deg, action):
    """README: the release preset narrows the corridor and direction splits to 15 degrees, but
    theta's split stays pi/6: a 20 degree forward move is `forward` in both presets."""
    th = math.radians(deg)
    ep = episode_from_waypoints(line((math.cos(th), math.sin(th), 0)), FAR)
    for preset in ("paper", "release"):
        assert first(ep, preset=preset)["action"] == action, preset


def test_unassigned_when_no_rule_applies():
    # dx_K = 0.5 is not > eps_f, dz_K = 0 -> neither eq. 7 nor eq. 8; far from target -> no stop
    r = first(episode_from_waypoints(line((0.1, 0, 0)), FAR))
    assert r["action"] is None and r["diagnosis"] is None and r["excluded"] == "unassigned"


def test_backward_motion_is_unassigned():
    r = first(episode_from_waypoints(line((-1, 0, 0)), FAR))
    assert r["excluded"] == "unassigned"


def test_fine_realign_when_target_not_front():
    # forward maneuver, target at azimuth +45deg -> D_t = front_right -> fine_realign
    r = first(episode_from_waypoints(line((1, 0, 0)), (60, 60, 0)))
    assert r["target_direction"] == "front_right" and r["diagnosis"] == "fine_realign"


# --- stopping (eq. 10-12) and terminal diagnoses ----------------------------------------------
CONVERGING = increments([(1.0, 0, 0), (0.8, 0, 0), (0.6, 0, 0), (0.4, 0, 0), (0.2, 0, 0)])  # m_K=.2, kappa=.8
CONTRACTING = increments([(1.0, 0, 0), (0.9, 0, 0), (0.8, 0, 0), (0.7, 0, 0), (0.6, 0, 0)])  # m_K=.6, kappa=.4
STEADY_SLOW = increments([(0.3, 0, 0)] * 5)  # m_K=.3 but kappa=0


def test_stop_yes_gives_hover_and_terminal_converging():
    r = first(episode_from_waypoints(CONVERGING, (5, 0, 0)))  # d_tar_K = |3.0 - 5| = 2 < 10
    assert r["b_prox"] and r["b_conv"] and r["stop"]
    assert (r["action"], r["diagnosis"]) == ("hover", "terminal_converging")
    assert r["kappa"] == pytest.approx(0.8) and r["m_K"] == pytest.approx(0.2)


def test_converging_but_far_is_not_stop():
    r = first(episode_from_waypoints(CONVERGING, (50, 0, 0)))  # d_tar_K = 47
    assert r["b_conv"] and not r["b_prox"] and not r["stop"]
    assert r["action"] == "forward"  # dx_K = 3.0


def test_approach_and_contract():
    r = first(episode_from_waypoints(CONTRACTING, (6, 0, 0)))  # d_tar_K = 2, m_K = .6 >= eps_m
    assert r["b_prox"] and not r["b_conv"] and not r["stop"]
    assert (r["action"], r["diagnosis"]) == ("forward", "approach_and_contract")


def test_no_contraction_no_terminal_diagnosis():
    r = first(episode_from_waypoints(STEADY_SLOW, (3, 0, 0)))  # kappa = 0 is not > eps_kappa = 0
    assert r["b_prox"] and not r["b_conv"] and r["diagnosis"] != "approach_and_contract"
    assert r["action"] == "forward" and r["diagnosis"] == "forward_progress"  # dx_K = 1.5


def test_proximity_threshold_is_strict():
    r = first(episode_from_waypoints(CONVERGING, (13.0, 0, 0)))  # d_tar_K = 10.0 exactly
    assert not r["b_prox"] and not r["stop"]


def test_wo_stop_variant_uses_proximity_alone():
    r = first(episode_from_waypoints(CONTRACTING, (6, 0, 0)), variant="wo_stop")
    assert r["stop"] and (r["action"], r["diagnosis"]) == ("hover", "terminal_converging")


# --- corridor (eq. 4-5) and corridor recovery ---------------------------------------------
LEFT_DEV = [(1.0, -1.0, 0.0)]  # p~ at t=1: rho=1.41 > eps_c, beta=-45deg < -30deg
RIGHT_DEV = [(1.0, 1.0, 0.0)]


def at_t1(waypoints, prefix, variant=None, target=FAR):
    return label_episode(episode_from_waypoints(waypoints, target, prefix=prefix), variant=variant)[1]


@pytest.mark.parametrize(
    "waypoints, diagnosis, excluded",
    [
        (line((1, 1, 0)), "lateral_realign_right", None),  # forward_right recovers
        (line((0, 0.1, 1)), "lateral_realign_right", None),  # align_right_down recovers
        (line((1, 0, 0)), "lateral_realign_right", None),  # forward with dy_K=0 > -eps_r
        (line((1, -0.04, 0)), "lateral_realign_right", None),  # dy_K=-0.2 > -0.25
        (line((1, -0.06, 0)), None, "corridor_incompatible"),  # forward, dy_K=-0.3 <= -eps_r
        (line((1, -1, 0)), None, "corridor_incompatible"),  # forward_left
        (line((0, -0.1, 1)), None, "corridor_incompatible"),  # align_left_down
        (line((0, 0, 1)), "vertical_realign", None),  # descend falls through
        (line((1, 0, 0.5)), "vertical_realign", None),  # forward_down falls through
    ],
)
def test_left_deviation_recovery(waypoints, diagnosis, excluded):
    r = at_t1(waypoints, LEFT_DEV)
    assert r["corridor_state"] == "corridor_left_deviation"
    assert (r["diagnosis"], r["excluded"]) == (diagnosis, excluded)


@pytest.mark.parametrize(
    "waypoints, diagnosis, excluded",
    [
        (line((1, -1, 0)), "lateral_realign_left", None),
        (line((0, -0.1, 1)), "lateral_realign_left", None),
        (line((1, 0.04, 0)), "lateral_realign_left", None),  # dy_K=0.2 < eps_r
        (line((1, 0.06, 0)), None, "corridor_incompatible"),  # dy_K=0.3 >= eps_r
        (line((1, 1, 0)), None, "corridor_incompatible"),
        (line((0, 0.1, 1)), None, "corridor_incompatible"),
        (line((0, 0, 1)), "vertical_realign", None),
    ],
)
def test_right_deviation_recovery(waypoints, diagnosis, excluded):
    r = at_t1(waypoints, RIGHT_DEV)
    assert r["corridor_state"] == "corridor_right_deviation"
    assert (r["diagnosis"], r["excluded"]) == (diagnosis, excluded)


def test_variant_without_corridor_skips_recovery():
    # same sample as the incompatible forward above; wo_corr uses the action-induced diagnosis
    r = at_t1(line((1, -0.06, 0)), LEFT_DEV, variant="wo_corr")
    assert r["excluded"] is None and r["diagnosis"] == "forward_progress"


def test_waypoint_only_variants_exclude_as_every_variant():
    # PROTOCOL.md: corridor_incompatible binds every corridor variant, unassigned every variant (issue 14)
    r = at_t1(line((1, -0.06, 0)), LEFT_DEV, variant="wo_vgsd")
    assert r["excluded"] == "corridor_incompatible"
    r = at_t1(line((0.1, 0, 0)), LEFT_DEV, variant="wo_cvs")
    assert r["excluded"] == "unassigned" and r["action"] is None


def test_terminal_rules_precede_corridor_recovery():
    r = at_t1(CONVERGING, LEFT_DEV, target=(1 + 5, -1, 0))
    assert r["corridor_state"] == "corridor_left_deviation" and r["diagnosis"] == "terminal_converging"


def codes(prior):
    return np.full(1, DIRECTION_CODE[prior])


def corr(p_xy, prior, th=PAPER):
    return CORRIDOR_STATES[int(corridor_state(np.array([[p_xy[0], p_xy[1], 0.0]]), codes(prior), th)[0])]


def at(beta_deg, r=10.0):
    b = math.radians(beta_deg)
    return (r * math.cos(b), r * math.sin(b))


@pytest.mark.parametrize(
    "prior, beta, paper, release",
    [
        ("front", 0, "corridor_centered", "corridor_centered"),
        ("front", 20, "corridor_centered", "corridor_right_deviation"),  # paper +-30, release +-15
        ("front", -29, "corridor_centered", "corridor_left_deviation"),
        ("front", -31, "corridor_left_deviation", "corridor_left_deviation"),
        ("front", 31, "corridor_right_deviation", "corridor_right_deviation"),
        ("front_left", -60, "corridor_centered", "corridor_left_deviation"),  # paper [-90,-30), release [-45,-15]
        ("front_left", -40, "corridor_centered", "corridor_centered"),
        ("front_left", -20, "corridor_right_deviation", "corridor_centered"),
        ("front_left", -100, "corridor_left_deviation", "corridor_left_deviation"),
        ("front_right", 60, "corridor_centered", "corridor_right_deviation"),
        ("front_right", 20, "corridor_left_deviation", "corridor_centered"),
        ("front_right", 100, "corridor_right_deviation", "corridor_right_deviation"),
        ("down", 170, "corridor_down_approach", "corridor_down_approach"),
    ],
)
def test_corridor_intervals_both_presets(prior, beta, paper, release):
    assert corr(at(beta), prior, PAPER) == paper
    assert corr(at(beta), prior, RELEASE) == release


@pytest.mark.parametrize(
    "th, ends",
    [
        # paper (eq. 4): front_left [-a, -g), front [-g, g], front_right (g, a]
        (PAPER, {("front_left", -1): True, ("front_left", 1): False, ("front", -1): True, ("front", 1): True,
                 ("front_right", -1): False, ("front_right", 1): True}),
        # release: all three closed
        (RELEASE, {(p, e): True for p in ("front_left", "front", "front_right") for e in (-1, 1)}),
    ],
    ids=["paper", "release"],
)
def test_corridor_interval_ends_exactly(th, ends):
    """in_corridor_interval at the exact bound values (no cos/sin round trip): inside or not,
    and an end left out lies on the side of the bound it belongs to."""
    a, g = th.alpha, th.gamma
    bounds = {"front_left": (-a, -g), "front": (-g, g), "front_right": (g, a)}
    for (prior, end), inside in ends.items():
        beta = bounds[prior][0 if end < 0 else 1]
        got_in, below, above = (x[0] for x in in_corridor_interval(np.array([beta]), codes(prior), th))
        assert bool(got_in) is inside, (prior, end)
        assert (bool(below), bool(above)) == ((False, False) if inside else (end < 0, end > 0)), (prior, end)
        # a micro-radian beyond the end is outside, on that side
        got_in, below, above = (x[0] for x in in_corridor_interval(np.array([beta + end * 1e-6]), codes(prior), th))
        assert not got_in and (bool(below), bool(above)) == (end < 0, end > 0), (prior, end)


def test_corridor_radius_keeps_centered():
    assert corr((-0.3, 0.3), "front") == "corridor_centered"  # rho = 0.42 < eps_c
    assert corr((-0.4, 0.4), "front") == "corridor_right_deviation"  # rho = 0.57, beta = 135deg


def test_release_beta_floors_x():
    _, beta = corridor_position(np.array([[-5.0, 1.0, 0.0]]), RELEASE)
    assert beta[0] == pytest.approx(math.atan2(1.0, 1e-6))
    _, beta = corridor_position(np.array([[-5.0, 1.0, 0.0]]), PAPER)
    assert beta[0] == pytest.approx(math.atan2(1.0, -5.0))


# --- target direction (project rule) -------------------------------------------------------
@pytest.mark.parametrize(
    "r, paper, release",
    [
        ((10, 0, 10), "down", "down"),  # elevation exactly 45deg: r_z >= |r_xy|
        ((10, 0, 9.9), "front", "front"),
        ((6, 8, 10), "down", "down"),  # |r_xy| = 10
        ((10, -10, 0), "front_left", "front_left"),
        ((10, -3, 0), "front", "front_left"),  # -16.7deg: inside 30, outside 15
        ((10, 3, 0), "front", "front_right"),
        ((-10, 1, 0), "front_right", "front_right"),  # behind falls into the lateral classes
        ((-10, -1, 0), "front_left", "front_left"),
        ((10, 0, -50), "front", "front"),  # above the UAV
    ],
)
def test_target_direction(r, paper, release):
    r = np.array([r], float)
    assert DIRECTIONS[int(target_direction(r, PAPER)[0])] == paper
    assert DIRECTIONS[int(target_direction(r, RELEASE)[0])] == release


# --- waypoints -------------------------------------------------------------------------------
def test_waypoints_repeat_final_pose_and_body_frame():
    # heading east (yaw 90deg): flying east is forward in the body frame
    ep = episode_from_waypoints([(1, 0, 0), (2, 0, 0)], FAR, yaw=math.pi / 2)
    lab = label_episode(ep)
    assert len(lab) == 2  # T=3 frames -> samples t=0,1
    np.testing.assert_allclose(lab[0]["waypoints_body"], [[1, 0, 0], [2, 0, 0], [2, 0, 0], [2, 0, 0], [2, 0, 0]], atol=1e-12)
    np.testing.assert_allclose(lab[1]["waypoints_body"], [[1, 0, 0]] * 5, atol=1e-12)
    assert ep.positions[2][1] == pytest.approx(-20 * 0 + 2.0)  # moved 2 m east


def test_stride_spaces_waypoints():
    ep = episode_from_waypoints(line((1, 0, 0), k=12), FAR)
    w = label_episode(ep, overrides={"stride": 2})[0]["waypoints_body"]
    np.testing.assert_allclose(w[:, 0], [2, 4, 6, 8, 10])


def test_fewer_than_two_frames_is_an_error():
    ep = episode_from_waypoints([], FAR)
    with pytest.raises(ValueError, match="fewer than 2 frames"):
        label_episode(ep)


def test_unknown_threshold_and_preset_are_errors():
    ep = episode_from_waypoints(line((1, 0, 0)), FAR)
    with pytest.raises(ValueError, match="eps_zz"):
        label_episode(ep, overrides={"eps_zz": 1})
    with pytest.raises(ValueError, match="unknown deliberation preset"):
        label_episode(ep, preset="nope")


def test_thresholds_are_configurable():
    ep = episode_from_waypoints(line((1, 0, 0.5)), FAR)
    assert first(ep)["action"] == "forward_down"
    assert first(ep, overrides={"eps_muz": 0.6})["action"] == "forward"
