"""Lost links bridged by prediction: a follower that stops hearing its only sender carries on
with the sender's last heard state, predicted forward (ptf_controllers.reference.BridgedLinks)."""

import numpy as np
import pytest
from conftest import PAPER_B, PAPER_L, SCENARIOS, write_toml

from ptf_controllers.graph import Topology, TopologyError
from ptf_controllers.reference import BridgedLinks
from ptf_mujoco.flight import runner
from ptf_mujoco.flight.metrics import formation_error
from ptf_mujoco.scenario import load_scenario



def test_bridged_graph_reroutes_each_lost_link_to_a_stand_in():
    topo = Topology.from_laplacian(PAPER_L, PAPER_B)
    br = topo.bridged([(4, 3), (1, 0)])
    assert br.n_followers == 8
    # follower 4 hears stand-in 7 with the weight it gave follower 3, and no longer hears 3
    assert br.adjacency[3, 2] == 0 and br.adjacency[3, 6] == topo.adjacency[3, 2] == 1
    # follower 1 hears stand-in 8 in the leader's place, with b_1
    assert br.leader_links[0] == 0 and br.adjacency[0, 7] == topo.leader_links[0] == 1
    # the stand-ins hear no one: their rows of H are zero
    assert not br.H[6:].any()
    # every other entry is the graph's own
    a = br.adjacency[:6, :6].copy()
    a[3, 2] = 1
    np.testing.assert_array_equal(a, topo.adjacency)
    # local errors: the stand-in holding the sender's state gives the full graph's delta exactly
    rng = np.random.default_rng(3)
    r, p0 = rng.normal(size=(6, 3)), rng.normal(size=3)
    full = topo.H @ r - topo.leader_links[:, None] * p0
    rb = np.vstack([r, r[2], p0])
    np.testing.assert_allclose((br.H @ rb - br.leader_links[:, None] * p0)[:6], full, atol=1e-12)
    with pytest.raises(TopologyError, match=r"\(4, 1\) is not a link"):
        topo.bridged([(4, 1)])


def test_bridged_links_predict_at_constant_rate():
    topo = Topology.from_laplacian(PAPER_L, PAPER_B)
    b = BridgedLinks([(4, 3)], topo, [[1.0, 2.0, 3.0]], [[0.5, -1.0, 0.0]], t0=14.0)
    np.testing.assert_allclose(b.states(16.0), [[2.0, 0.0, 3.0]], atol=1e-15)
    with pytest.raises(ValueError, match="one row per link"):
        BridgedLinks([(4, 3)], topo, np.zeros((2, 3)), np.zeros((2, 3)), t0=0.0)


# The hexagon with a leader at constant velocity and follower 4 cut off from follower 3 (its only
# sender) for 2 s: followers 4-6 lose every path to the leader.
STEADY = """
name = "steady_leader_drop"
duration = 13.0
[leader]
position = [3.0, 2.0, 3.0]
velocity = { offset = [1.2, 0.6, 0.0], cos = [0.0, 0.0, 0.0], sin = [0.0, 0.0, 0.0] }  # the base's terms zeroed
[[faults.link_drop]]
receiver = 4
sender = 3
start = 9.0
end = 11.0
"""


def _errors(scenario, bridge: bool, monkeypatch):
    if not bridge:
        orig = runner._LawSchedule.__init__
        monkeypatch.setattr(runner._LawSchedule, "__init__",
                            lambda self, law, sc, bridge=True: orig(self, law, sc, bridge=False))
    run = runner.run_controller(scenario, scenario.controllers[0])
    monkeypatch.undo()
    return run.result.t, formation_error(run.result), run


def test_a_cut_off_follower_keeps_a_steady_leader_through_the_prediction(tmp_path, monkeypatch):
    sc = load_scenario(write_toml(tmp_path, STEADY, extends="hexagon_case1.toml"))
    t, e_b, run = _errors(sc, True, monkeypatch)
    _, e_c, _ = _errors(sc, False, monkeypatch)
    during = (t >= 9.0) & (t < 11.0)
    # A leader at constant velocity is predicted exactly from what follower 3's reference held
    # when the link went (the reference moves with the leader after T_r): the cut-off followers
    # stay within the scenario's settle_tol, as without the drop.
    assert e_b[during][:, 3:].max() <= sc.settle_tol
    (d,) = run.summary_record.faults
    assert max(d.worst_during[3:]) <= sc.settle_tol and max(d.worst_after[3:]) <= sc.settle_tol
    # Cut off without the prediction, their references stop at the last position heard: the
    # error grows with the leader's displacement, |v0| 1.34 m/s times up to 2 s (a third of it
    # is a bound the tracking layer's lag cannot take away).
    assert e_c[during][:, 3:].max() >= np.hypot(1.2, 0.6) * 2.0 / 3


def test_a_follower_that_still_hears_others_drops_the_lost_link(monkeypatch):
    # link_drop.toml: follower 1 stops hearing follower 6 and still hears the leader and
    # follower 2; the lost link is dropped, not predicted, so the run is the one without bridging
    sc = load_scenario(SCENARIOS / "faults" / "link_drop.toml", duration=16.5)
    _, e_b, _ = _errors(sc, True, monkeypatch)
    _, e_c, _ = _errors(sc, False, monkeypatch)
    np.testing.assert_array_equal(e_b, e_c)


def test_the_tree_breaking_drop_stays_within_the_leaders_prediction_error():
    from conftest import shared_flight

    f = shared_flight("faults/link_drop_tree.toml", duration=18.0)
    (d,) = f.run.summary_record.faults
    # The leader of hexagon_case1, predicted at its velocity of 14 s, is off by at most 2.35 m over
    # 14-16 s (its position integrated from the scenario's velocity law); the cut-off followers'
    # references follow follower 3's prediction, which follows that of the leader, so their error
    # during the drop stays below it plus the tolerance they hold without a drop (settle_tol).
    sc = f.scenario
    t = np.linspace(14.0, 16.0, 2001)
    p, v14 = sc.leader_velocity.integral(t), sc.leader_velocity(np.array([14.0]))[0]
    bound = np.linalg.norm(p - p[0] - (t - 14.0)[:, None] * v14, axis=1).max()
    # (by hand from dp0/dt = [0.8 + cos 0.8 t, cos 2 t, 0.3 sin 0.5 t]: 2.35 m)
    assert 2.3 < bound < 2.4
    assert max(d.worst_during[3:]) <= bound + f.scenario.settle_tol


def _drops(text: str, tmp_path, name: str):
    return load_scenario(write_toml(tmp_path, STEADY.replace(
        "[[faults.link_drop]]\nreceiver = 4\nsender = 3\nstart = 9.0\nend = 11.0\n", text), name,
        extends="hexagon_case1.toml"))


def test_overlapping_drops_of_one_link_are_one_lost_link(tmp_path):
    # Two drops of the same link that overlap take it out once: the run is the one of a single
    # drop over their union, bit for bit (not a link heard twice over its stand-ins).
    one = _drops("[[faults.link_drop]]\nreceiver = 4\nsender = 3\nstart = 9.0\nend = 11.0\n", tmp_path, "a.toml")
    two = _drops("[[faults.link_drop]]\nreceiver = 4\nsender = 3\nstart = 9.0\nend = 10.0\n"
                 "[[faults.link_drop]]\nreceiver = 4\nsender = 3\nstart = 9.5\nend = 11.0\n", tmp_path, "b.toml")
    a = runner.run_controller(one, one.controllers[0], min_feasible_tp=False)
    b = runner.run_controller(two, two.controllers[0], min_feasible_tp=False)
    np.testing.assert_array_equal(a.result.follower_pos, b.result.follower_pos)


def test_each_lost_link_is_predicted_from_what_was_heard_when_it_was_lost(tmp_path):
    # Follower 1 hears the leader and followers 2 and 6. It loses 2 at 1 s and 6 at 1.5 s (it
    # still hears the leader: both dropped), then the leader at 2 s (it hears no one: all three
    # bridged). Each prediction starts from the broadcast of the period its own link was lost,
    # not of 2 s. Broadcasts here carry their time as the state, at rate 0.
    sc = _drops("[[faults.link_drop]]\nreceiver = 1\nsender = 2\nstart = 1.0\nend = 3.0\n"
                "[[faults.link_drop]]\nreceiver = 1\nsender = 6\nstart = 1.5\nend = 3.0\n"
                "[[faults.link_drop]]\nreceiver = 1\nsender = 0\nstart = 2.0\nend = 3.0\n", tmp_path, "c.toml")
    import types

    sch = runner._LawSchedule(types.SimpleNamespace(topology=sc.topology), sc)  # (a law: what has a topology)
    dt, seen = 0.01, {}
    for k in range(260):
        t = k * dt
        law, bridge = sch.at(t)
        if bridge is not None:
            seen[round(t, 2)] = (bridge.links.tolist(), bridge.states(t)[:, 0].tolist())
        sch.hear(t + dt, np.full((7, 3), t + dt), np.zeros((7, 3)))
    assert 1.99 not in seen  # the leader still heard: nothing bridged
    links, start = seen[2.0]
    assert links == [[1, 2], [1, 6], [1, 0]]
    np.testing.assert_allclose(start, [1.0, 1.5, 2.0], atol=1e-12)


def test_drops_that_only_together_cut_a_follower_off_each_report_it(tmp_path):
    # follower 1 hears the leader, follower 2 and follower 6; each drop alone keeps it reached,
    # the three together (overlapping over 2-3 s) cut it off, and follower 2, which hears only
    # follower 1, with it: every one of the three drops reports followers 1 and 2 cut off
    sc = _drops("[[faults.link_drop]]\nreceiver = 1\nsender = 2\nstart = 1.0\nend = 3.0\n"
                "[[faults.link_drop]]\nreceiver = 1\nsender = 6\nstart = 1.5\nend = 3.0\n"
                "[[faults.link_drop]]\nreceiver = 1\nsender = 0\nstart = 2.0\nend = 3.0\n", tmp_path, "d.toml")
    import types

    sch = runner._LawSchedule(types.SimpleNamespace(topology=sc.topology), sc)
    reports = sch.report()
    assert [r.unreachable for r in reports] == [(1, 2)] * 3
    assert all(r.breaks_spanning_tree for r in reports)
    # a drop with nothing overlapping it judges its own link only
    alone = _drops("[[faults.link_drop]]\nreceiver = 1\nsender = 0\nstart = 2.0\nend = 3.0\n", tmp_path, "e.toml")
    (r,) = runner._LawSchedule(types.SimpleNamespace(topology=alone.topology), alone).report()
    assert r.unreachable == () and not r.breaks_spanning_tree
