import numpy as np
import pytest
from conftest import PAPER_B, PAPER_L
from ptf_controllers.graph import Topology, TopologyError


def test_paper_topology_has_positive_lemma1_weights_and_spd_h_bar(paper_topology):
    t = paper_topology
    # zeta = H^{-T} 1 solved by hand for the paper's graph: [8/3, 7, 10/3, 17/3, 14/3, 11/3]
    np.testing.assert_allclose(t.zeta, [8 / 3, 7, 10 / 3, 17 / 3, 14 / 3, 11 / 3], rtol=1e-12)
    assert np.allclose(t.H_bar, t.H_bar.T)
    assert np.all(np.linalg.eigvalsh(t.H_bar) > 0)
    assert t.lambda_min_H_bar == pytest.approx(np.linalg.eigvalsh(t.H_bar).min())


def test_h_is_laplacian_plus_leader_links(paper_topology):
    np.testing.assert_array_equal(paper_topology.H, np.array(PAPER_L) + np.diag(PAPER_B))


def test_graph_without_spanning_tree_names_unreachable_followers():
    lap = np.array(PAPER_L, float)
    # follower 2 no longer hears follower 1, and the leader only talks to follower 1:
    # 3 hears only 2, 4 only 3, ... so 2..6 are cut off
    lap[1] = [0, 0, 0, 0, 0, 0]
    with pytest.raises(TopologyError, match=r"followers \[2, 3, 4, 5, 6\] cannot be reached"):
        Topology.from_laplacian(lap, [1, 0, 0, 0, 0, 0])


@pytest.mark.parametrize(
    "adj, links, match",
    [
        ([[0, 1]], [1], "square"),
        ([[0, -1], [1, 0]], [1, 1], ">= 0"),
        ([[1, 0], [1, 0]], [1, 1], "diagonal"),
        ([[0, np.nan], [1, 0]], [1, 1], "finite"),
        ([[0, 1], [1, 0]], [1, 1, 1], "expected 2"),
    ],
)
def test_malformed_graphs_are_rejected(adj, links, match):
    with pytest.raises(TopologyError, match=match):
        Topology(adj, links)


def test_edges_list_leader_links_then_follower_links(paper_topology):
    e = paper_topology.edges()
    assert {(1, 0), (3, 0)} <= set(map(tuple, e))
    assert len(e) == 2 + 7  # two leader links, seven follower links in L
