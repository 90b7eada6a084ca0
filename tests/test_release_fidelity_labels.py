"""Issue 14, items 5-6: label ties decided as exact arithmetic would, and one sample pool for
every variant. Every expected label is derived by hand from PROTOCOL.md section 2 with exact
arithmetic; each case is flown at several headings and offsets, where float64 rounds the
boundary value to either side of its threshold."""
import math

import numpy as np
import pytest

from dbfly.deliberation import label_episode, label_episodes
from dbfly.deliberation.ties import TIE_TOL, ge, gt, le, lt
from helpers import episode_from_waypoints, line

# headings and starts at which the same body-frame motion must give the same labels
FRAMES = [(0.0, (0.0, 0.0, -20.0)), (0.3, (123.4, -56.7, -20.3)), (1.1, (-0.7, 981.3, -33.1)),
          (2.5, (17.17, 3.03, -41.9)), (-2.0, (-250.25, -77.7, -12.6))]
FAR = (100.0, 0.0, 20.0)


def first(waypoints, target, frame, prior="front", prefix=(), **kw):
    yaw, start = frame
    ep = episode_from_waypoints(waypoints, target, prior=prior, start=start, yaw=yaw, prefix=prefix)
    return label_episode(ep, **kw)[len(prefix)]


def test_comparisons_treat_a_tie_within_the_tolerance_as_equality():
    assert not gt(0.5 + 1e-16, 0.5) and not lt(0.5 - 1e-16, 0.5)
    assert ge(0.5 - 1e-16, 0.5) and le(0.5 + 1e-16, 0.5)
    assert gt(0.5 + 10 * TIE_TOL, 0.5) and lt(0.5 - 10 * TIE_TOL, 0.5)
    assert TIE_TOL < 1e-3 * 0.25  # small against the smallest non-zero threshold (eps_l = eps_muz = eps_r = 0.25)


# --- constant speed: kappa = m_1 - m_K = 0 exactly, so kappa > eps_kappa (= 0) is false ------
@pytest.mark.parametrize("frame", FRAMES)
def test_slow_constant_speed_near_the_target_is_unassigned_not_a_stop(frame):
    # 0.1 m per frame straight ahead, target 1 m past p_{t+K}: b_prox (d = 1 < 10) and m_K = 0.1 < eps_m,
    # but kappa = 0 -> b_conv false -> S no; dx_K = 0.5 is not > eps_f and dz_K = 0 -> no maneuver: unassigned
    r = first(line((0.1, 0, 0)), (1.5, 0, 0), frame)
    assert (r["stop"], r["b_conv"], r["action"], r["excluded"]) == (False, False, None, "unassigned")


@pytest.mark.parametrize("frame", FRAMES)
def test_constant_speed_near_the_target_is_progress_not_approach(frame):
    # 1 m per frame, target 3 m past p_{t+K}: b_prox, kappa = 0 -> neither S (rule 1) nor
    # approach_and_contract (rule 2: kappa > eps_kappa false); forward, D = front -> forward_progress
    r = first(line((1.0, 0, 0)), (8.0, 0, 0), frame)
    assert (r["stop"], r["action"], r["diagnosis"]) == (False, "forward", "forward_progress")


@pytest.mark.parametrize("frame", FRAMES)
def test_constant_speed_descent_near_the_target_is_vertical_realign(frame):
    # 0.2 m down per frame above the target: b_prox, m_K = 0.2 < eps_m, kappa = 0 -> no stop;
    # dz_K = 1 > eps_d, |dx_K| = 0 < eps_s, |dy_K| = 0 -> descend; centred corridor -> vertical_realign
    r = first(line((0, 0, 0.2)), (0, 0, 5.0), frame, prior="down")
    assert (r["stop"], r["action"], r["diagnosis"]) == (False, "descend", "vertical_realign")


# --- exact boundaries of the maneuver rules (eq. 7-9 and the lateral splits) ----------------
T30 = math.tan(math.pi / 6)
BOUNDARY_MANEUVERS = [
    # (per-frame increment, action, diagnosis): hand-derived, every comparison at its threshold
    ((0.1, 0, 0), None, None),  # dx_K = 0.5: not > eps_f (eq. 8) -> unassigned
    ((0, 0, 0.1), None, None),  # dz_K = 0.5: not > eps_d (eq. 7); dx_K = 0 -> unassigned
    ((0.4, 0, 1.0), "forward", "forward_progress"),  # |dx_K| = 2: not < eps_s -> not eq. 7; eq. 8; mu_x = 0.4
    ((0.5, 0, 0.3), "forward", "forward_progress"),  # |dx_K| = 2.5 >= eps_s; mu_x = 0.5: not > eps_mux (eq. 9)
    ((1.0, 0, 0.25), "forward", "forward_progress"),  # mu_z = 0.25: not > eps_muz (eq. 9)
    ((0, -0.05, 1.0), "descend", "vertical_realign"),  # dy_K = -0.25: not < -eps_l
    ((0, 0.05, 1.0), "descend", "vertical_realign"),  # dy_K = 0.25: not > eps_l
    ((1.0, -T30, 0), "forward", "forward_progress"),  # theta = -30 deg: not < -gamma
    ((1.0, T30, 0), "forward", "forward_progress"),  # theta = 30 deg: not > gamma
]


@pytest.mark.parametrize("frame", FRAMES)
@pytest.mark.parametrize("step, action, diagnosis", BOUNDARY_MANEUVERS)
def test_maneuver_boundaries(step, action, diagnosis, frame):
    r = first(line(step), FAR, frame)
    assert (r["action"], r["diagnosis"], r["stop"]) == (action, diagnosis, False)
    assert r["excluded"] == (None if action else "unassigned")


# --- exact boundaries of the stop rule (eq. 11) --------------------------------------------
@pytest.mark.parametrize("frame", FRAMES)
def test_stop_boundaries(frame):
    slowing = [(1.0, 0, 0), (0.8, 0, 0), (0.7, 0, 0), (0.6, 0, 0), (0.5, 0, 0)]  # m_K = 0.5, kappa = 0.5
    wps = list(np.cumsum(slowing, axis=0))  # p_{t+K} = (3.6, 0, 0)
    # m_K = 0.5: not < eps_m -> b_conv false; target 1 m past p_{t+K} (b_prox) -> no stop;
    # rule 2: b_prox and kappa = 0.5 > 0 -> approach_and_contract
    r = first(wps, (4.6, 0, 0), frame)
    assert (r["b_prox"], r["b_conv"], r["stop"], r["diagnosis"]) == (True, False, False, "approach_and_contract")
    # d^tar_K = 10 exactly: not < delta -> b_prox false (a converging last step: m_K = 0.4)
    wps = list(np.cumsum(slowing[:4] + [(0.4, 0, 0)], axis=0))  # p_{t+K} = (3.5, 0, 0)
    r = first(wps, (13.5, 0, 0), frame)
    assert (r["b_prox"], r["b_conv"], r["stop"], r["action"]) == (False, True, False, "forward")


# --- exact boundaries of the target direction ----------------------------------------------
@pytest.mark.parametrize("frame", FRAMES)
@pytest.mark.parametrize("target, direction", [
    ((30.0, 30.0 * T30, 0.0), "front"),  # phi = 30 deg: not > gamma
    ((30.0, -30.0 * T30, 0.0), "front"),  # phi = -30 deg: not < -gamma
    ((30.0, 40.0, 50.0), "down"),  # r_z = 50 = |r_xy|: atan2 = 45 deg >= 90 - 45 -> in the down cone
])
def test_target_direction_boundaries(target, direction, frame):
    assert first(line((1.0, 0, 0)), target, frame)["target_direction"] == direction


# --- exact boundaries of the corridor (eq. 4-5) and of corridor recovery (rule 3) -----------
def at(beta_deg, rho=3.0):
    b = math.radians(beta_deg)
    return (rho * math.cos(b), rho * math.sin(b), 0.0)


@pytest.mark.parametrize("frame", FRAMES)
@pytest.mark.parametrize("prior, beta, preset, state", [
    ("front", -30.0, "paper", "corridor_centered"),  # B(front) = [-g, g] closed
    ("front", 30.0, "paper", "corridor_centered"),
    ("front_left", -90.0, "paper", "corridor_centered"),  # B(front_left) = [-a, -g): -a inside
    ("front_left", -30.0, "paper", "corridor_right_deviation"),  # -g outside, above
    ("front_right", 30.0, "paper", "corridor_left_deviation"),  # B(front_right) = (g, a]: g outside, below
    ("front_right", 90.0, "paper", "corridor_centered"),  # a inside
    ("front_left", -15.0, "release", "corridor_centered"),  # release: [-45, -15] closed
    ("front_left", -45.0, "release", "corridor_centered"),
    ("front_right", 15.0, "release", "corridor_centered"),  # [15, 45] closed
])
def test_corridor_interval_boundaries(prior, beta, preset, state, frame):
    r = first(line((1.0, 0, 0)), FAR, frame, prior=prior, prefix=[at(beta)], preset=preset)
    assert r["corridor_state"] == state


@pytest.mark.parametrize("frame", FRAMES)
def test_corridor_radius_boundary(frame):
    # rho = 0.5 = eps_c: not < eps_c; beta = 90 deg is right of B(front) -> right deviation
    r = first(line((1.0, 0, 0)), FAR, frame, prefix=[(0.0, 0.5, 0.0)])
    assert r["corridor_state"] == "corridor_right_deviation"


@pytest.mark.parametrize("frame", FRAMES)
@pytest.mark.parametrize("beta, dy, diagnosis, excluded", [
    (-60.0, -0.05, None, "corridor_incompatible"),  # left deviation, forward, dy_K = -0.25 <= -eps_r
    (60.0, 0.05, None, "corridor_incompatible"),  # right deviation, forward, dy_K = 0.25 >= eps_r
    (-60.0, -0.04, "lateral_realign_right", None),  # dy_K = -0.2 > -eps_r: recovery allowed
])
def test_corridor_recovery_boundaries(beta, dy, diagnosis, excluded, frame):
    r = first(line((1.0, dy, 0)), FAR, frame, prefix=[at(beta)])
    assert (r["action"], r["diagnosis"], r["excluded"]) == ("forward", diagnosis, excluded)


# --- item 5: one sample pool for every variant (PROTOCOL.md section 2) ----------------------
def wandering(seed, n=30):
    """An expert-like flight with slow, lateral and descending stretches (every exclusion occurs)."""
    from dbfly.data.episode import Episode
    from dbfly.geometry import yaw_to_quat

    rng = np.random.default_rng(seed)
    yaw, p = rng.uniform(-math.pi, math.pi), np.array([0.0, 0.0, -30.0])
    pos, yaws = [p.copy()], [yaw]
    for _ in range(n - 1):
        yaw += rng.normal(0, 0.4)
        hover = rng.random() < 0.3  # slow stretches: no maneuver applies (unassigned)
        step, dz = (rng.uniform(0, 0.1), 0.0) if hover else (rng.uniform(0.3, 1.5), rng.normal(0.2, 0.5))
        p = p + np.array([step * math.cos(yaw), step * math.sin(yaw), dz])
        pos.append(p.copy())
        yaws.append(yaw)
    pos = np.array(pos)
    prior = ("front_left", "front", "front_right")[seed % 3]
    return Episode(f"w{seed}", "train", "s", "", "", prior, pos[-1] + rng.normal(0, 3, 3), pos, yaw_to_quat(np.array(yaws)))


def pool(sample_set):
    """The samples a variant trains on before rebalancing: (episode, t, answer) of every kept row."""
    from dbfly.data.samples import samples_at

    labels = sample_set.labels
    rows = np.flatnonzero(labels.kept)
    return [(s.episode_id, s.t, s.corridor_state, s.answer) for s in samples_at(labels, rows, EPISODES, sample_set.variant)]


EPISODES = [wandering(s) for s in range(12)]


@pytest.mark.parametrize("with_sampling, without", [("wo_cv", "wo_cvs"), ("full", "wo_s")])
def test_variants_differing_only_in_sampling_train_on_the_same_pool(with_sampling, without):
    from dbfly.data.samples import build_samples

    a, b = build_samples(EPISODES, with_sampling), build_samples(EPISODES, without)
    assert a.excluded == b.excluded and a.excluded["unassigned"] > 0  # the pool leaves out the same samples
    assert pool(a) == pool(b)
    # without rebalancing the variant trains on exactly that pool
    assert [(s.episode_id, s.t, s.corridor_state, s.answer) for s in b.samples] == pool(b)


def test_every_variant_excludes_unassigned_and_every_corridor_variant_corridor_incompatible():
    from dbfly.variants import PAPER_VARIANTS, get_variant

    base = label_episodes(EPISODES, variant="full")
    unassigned = base.names("excluded").count("unassigned")
    assert unassigned > 0 and base.names("excluded").count("corridor_incompatible") > 0
    for name in PAPER_VARIANTS:
        v = get_variant(name)
        ex = label_episodes(EPISODES, variant=v).names("excluded")
        # the same stop labels give the same maneuvers, so the same unassigned samples (w/o Stop hovers on b_prox)
        assert ex.count("unassigned") > 0 and (v.stop_label == "proximity" or ex.count("unassigned") == unassigned)
        assert (ex.count("corridor_incompatible") > 0) == v.corridor, name
    # the hand-built slow sample (dx_K = 0.5, no maneuver) is unassigned for the waypoint-only variants too
    slow = episode_from_waypoints(line((0.1, 0, 0)), FAR)
    for name in ("wo_vgsd", "wo_cv", "wo_cvs"):
        assert label_episode(slow, variant=name)[0]["excluded"] == "unassigned"
