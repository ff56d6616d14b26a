"""The sensor channel (ptf_mujoco.flight.sensing) and the [sensing] table of scenario files.

The channel is checked against what it is meant to be: its noise against the Gaussian it
draws from (bounds from the sampling error of the number of draws), its losses against the
binomial, its rate against the count of multiples of 1 / rate in a time span, its latency on
a ramp (each sample equals the true position ``latency`` earlier). The table is checked
against the figures its presets cite, and for one-line errors.
"""

from __future__ import annotations

import math
import re

import numpy as np
import pytest
from conftest import SCENARIOS, write_toml

from ptf_mujoco.base.errors import ScenarioError
from ptf_mujoco.flight.sensing import SensorChannel, per_receiver, sensing_rng
from ptf_mujoco.scenario import load_scenario, shipped_files
from ptf_mujoco.scenario.sensing import PRESETS
from ptf_mujoco.scenario.spec import SensingSpec

LAW_DT = 0.01  # s, the shipped scenarios' law period (rates.outer_dt)


def fan_in(n_links: int) -> np.ndarray:
    """Links (i, 0), i = 1..n_links: every follower hears the leader (vehicle 0)."""
    return np.stack([np.arange(1, n_links + 1), np.zeros(n_links, dtype=int)], axis=1)


def run_channel(channel: SensorChannel, truth, n_periods: int):
    """Call the channel once per law period t = k LAW_DT, k = 0..n_periods; (t, Measurements) per call."""
    return [(k * LAW_DT, channel(k * LAW_DT, truth(k * LAW_DT))) for k in range(n_periods + 1)]


# ============================================================================ the channel
def test_the_noise_is_gaussian_with_the_given_sigma_and_independent_per_link():
    sigma, n_links, n_periods = 0.02, 400, 250
    channel = SensorChannel(SensingSpec(position_noise=sigma), fan_in(n_links), LAW_DT, sensing_rng(3))
    truth = np.zeros((n_links + 1, 3))
    truth[0] = [1.0, -2.0, 3.0]  # the leader, still
    out = run_channel(channel, lambda t: truth, n_periods)
    err = np.stack([m.position for _t, m in out]) - truth[0]  # (K, L, 3)
    n = err.size  # 301 k draws
    # the sample mean of n N(0, sigma^2) draws has std sigma / sqrt(n): 5 of those (1 in 1.7 million)
    assert abs(err.mean()) < 5 * sigma / math.sqrt(n)
    # the sample std of n Gaussian draws has relative std 1 / sqrt(2 n) (0.13 %): 5 of those
    assert abs(err.std() / sigma - 1) < 5 / math.sqrt(2 * n)
    # per axis too (n / 3 draws each)
    for axis in range(3):
        assert abs(err[..., axis].std() / sigma - 1) < 5 / math.sqrt(2 * n / 3)
    # independent across links: the correlation of two links' errors over K * 3 pairs has std
    # 1 / sqrt(K * 3) for independent draws; 5 of those
    a, b = err[:, 0].ravel(), err[:, 1].ravel()
    assert abs(np.corrcoef(a, b)[0, 1]) < 5 / math.sqrt(a.size)


def test_each_sample_is_lost_with_the_given_probability_independently():
    p, n_links, n_periods = 0.3, 200, 400
    channel = SensorChannel(SensingSpec(loss=p), fan_in(n_links), LAW_DT, sensing_rng(5))
    out = run_channel(channel, lambda t: np.zeros((n_links + 1, 3)), n_periods)
    got = np.zeros((n_periods + 1, n_links), dtype=bool)
    for k, (_t, m) in enumerate(out):
        got[k, m.link] = True
    n = got.size
    # the lost fraction of n Bernoulli(p) draws has std sqrt(p (1 - p) / n): 5 of those
    assert abs((~got).mean() - p) < 5 * math.sqrt(p * (1 - p) / n)
    # independent per link: two links lost together with probability p^2
    both = (~got[:, ::2] & ~got[:, 1::2]).ravel()
    assert abs(both.mean() - p * p) < 5 * math.sqrt(p * p * (1 - p * p) / both.size)
    # what arrives is the sample itself (no noise set): positions exactly the truth
    assert all(np.array_equal(m.position, np.zeros((m.link.size, 3))) for _t, m in out)


@pytest.mark.parametrize("rate", [10.0, 30.0, 100.0])
def test_samples_are_taken_at_the_rate(rate):
    span = 10.0  # s
    n_periods = int(round(span / LAW_DT))
    channel = SensorChannel(SensingSpec(rate=rate), fan_in(2), LAW_DT, sensing_rng(0))
    out = run_channel(channel, lambda t: np.zeros((3, 3)), n_periods)
    stamps = np.array([m.stamp[0] for _t, m in out if m.link.size])
    # the multiples k / rate in [0, span]: floor(span * rate) + 1 of them
    k = np.arange(math.floor(span * rate + 1e-9) + 1)
    assert stamps.size == k.size
    # each is taken at the first law period at or after k / rate (the sensor's clock on the law's grid)
    lag = stamps - k / rate
    assert np.all(lag > -1e-9) and np.all(lag < LAW_DT - 1e-9)
    # and both links are sampled together, one sample each per period
    assert all(np.array_equal(np.sort(m.link), [0, 1]) for _t, m in out if m.link.size)


def test_a_sample_is_the_position_latency_earlier_on_a_ramp():
    # every vehicle on its own ramp p(t) = p0 + v t
    n_links = 5
    rng = np.random.default_rng(1)
    p0 = rng.uniform(-5, 5, (n_links + 1, 3))
    v = rng.uniform(-3, 3, (n_links + 1, 3))
    links = np.stack([np.arange(1, n_links + 1), np.arange(n_links)], axis=1)  # i hears i - 1

    def ramp(t):
        return p0 + v * t

    latency = 0.05  # a multiple of the law period: delivered exactly 5 periods later
    channel = SensorChannel(SensingSpec(latency=latency), links, LAW_DT, sensing_rng(0))
    out = run_channel(channel, ramp, 300)
    delivered = [(t, m) for t, m in out if m.link.size]
    assert delivered[0][0] == pytest.approx(latency, abs=1e-12)  # nothing before the first sample is due
    assert len(delivered) == 300 + 1 - 5  # every period's sample, once latency has passed
    for t, m in delivered:
        senders = links[m.link, 1]
        # the stamp is latency before arrival and the value the sender's true position then (1e-12: rounding of t)
        np.testing.assert_allclose(m.stamp, t - latency, atol=1e-12)
        np.testing.assert_allclose(m.position, ramp(t - latency)[senders], rtol=0, atol=1e-12)

    # a latency that is not a multiple of the period arrives at the first period after it
    latency = 0.033
    channel = SensorChannel(SensingSpec(latency=latency, rate=20.0), links, LAW_DT, sensing_rng(0))
    for t, m in run_channel(channel, ramp, 300):
        if m.link.size:
            age = t - m.stamp
            assert np.all(age >= latency - 1e-12) and np.all(age < latency + LAW_DT - 1e-12)
            senders = links[m.link, 1]
            np.testing.assert_allclose(m.position, p0[senders] + v[senders] * m.stamp[:, None], atol=1e-12)


def test_the_ideal_sensor_passes_the_true_positions_through():
    links = np.array([[1, 0], [2, 1], [1, 2]])
    channel = SensorChannel(PRESETS["ideal"], links, LAW_DT, sensing_rng(0))
    rng = np.random.default_rng(2)
    for k in range(20):
        p = rng.normal(size=(3, 3))
        m = channel(k * LAW_DT, p)
        assert np.array_equal(m.link, [0, 1, 2]) and np.all(m.stamp == k * LAW_DT)
        assert np.array_equal(m.position, p[links[:, 1]])  # to the bit


def test_the_stream_is_the_scenarios_seed_and_not_the_faults_stream():
    sc = load_scenario(SCENARIOS / "hexagon_case1.toml")
    sc_noisy = _with_sensing(sc, SensingSpec(position_noise=0.01, loss=0.2))

    def draws(scenario, seed=None):
        ch = SensorChannel.for_scenario(scenario, rng=None if seed is None else sensing_rng(seed))
        return np.concatenate([ch(k * LAW_DT, np.zeros((7, 3))).position.ravel() for k in range(10)])

    a, b = draws(sc_noisy), draws(sc_noisy)
    assert np.array_equal(a, b)  # one seed, one stream
    assert not np.array_equal(a[:20], draws(sc_noisy, seed=sc.seed + 1)[:20])
    # the [faults] noise draws default_rng(seed): the sensing stream is another one
    assert not np.allclose(sensing_rng(sc.seed).normal(size=20), np.random.default_rng(sc.seed).normal(size=20))
    # the scenario's graph gives the links: one per leader link and per a_ij > 0
    topo = sc.topology
    ch = SensorChannel.for_scenario(sc)
    assert ch.n_links == np.count_nonzero(topo.leader_links) + np.count_nonzero(topo.adjacency)


def test_per_receiver_lays_links_out_by_receiver_and_sender():
    links = np.array([[1, 0], [2, 1], [1, 2]])
    vals = np.arange(9.0).reshape(3, 3)
    grid = per_receiver(links, vals, 3)
    assert grid.shape == (3, 3, 3)
    np.testing.assert_array_equal(grid[1, 0], vals[0])
    np.testing.assert_array_equal(grid[2, 1], vals[1])
    np.testing.assert_array_equal(grid[1, 2], vals[2])
    assert np.isnan(grid[0]).all() and np.isnan(grid[2, 0]).all()  # no such links


def test_bad_links_and_rates_are_refused():
    with pytest.raises(ValueError, match=r"\(L, 2\) int array"):
        SensorChannel(PRESETS["ideal"], [[1.0, 0.0]], LAW_DT, sensing_rng(0))
    with pytest.raises(ValueError, match="leader listens to no one"):
        SensorChannel(PRESETS["ideal"], [[0, 1]], LAW_DT, sensing_rng(0))
    with pytest.raises(ValueError, match="above the law's 50 Hz"):
        SensorChannel(PRESETS["mocap"], [[1, 0]], 0.02, sensing_rng(0))


def _with_sensing(scenario, spec):
    import dataclasses

    return dataclasses.replace(scenario, sensing=spec)


# ============================================================================ the [sensing] table
def _load(tmp_path, text: str):
    # line_example3: a MuJoCo scenario without a [sensing] table (the hexagon scenarios have one)
    return load_scenario(write_toml(tmp_path, text, extends="line_example3.toml"))


#: The presets' figures as their sources give them (ptf_mujoco/scenario/sensing.py and
#: docs/sensing.md cite each): (position_noise [m], latency [s], rate [Hz], loss).
CITED = {
    "mocap": (0.001, 0.010, 100.0, 0.0),  # Merriaux et al. 2017 (< 2 mm); Crazyswarm 11 ms; 100 Hz
    "rtk": (0.02, 0.050, 10.0, 0.0),  # Trimble 5700 RTK 2 cm + 2 ppm; < 20 ms + radio; 10 Hz
    "uwb": (0.10, 0.020, 50.0, 0.0),  # DW1000 10 cm; one 16 ms TDoA frame; 50 Hz
}


@pytest.mark.parametrize("name", sorted(CITED))
def test_presets_parse_to_their_cited_numbers(tmp_path, name):
    s = _load(tmp_path, f'[sensing]\npreset = "{name}"\n').sensing
    assert (s.preset, s.position_noise, s.latency, s.rate, s.loss) == (name, *CITED[name])


def test_without_the_table_a_scenario_senses_ideally(tmp_path):
    s = _load(tmp_path, "").sensing
    assert s == SensingSpec() == PRESETS["ideal"]
    assert (s.position_noise, s.latency, s.rate, s.loss) == (0.0, 0.0, None, 0.0)
    assert s.is_ideal(LAW_DT) and s.sample_period(LAW_DT) == LAW_DT
    assert _load(tmp_path, "[sensing]\n").sensing == PRESETS["ideal"]


def test_the_hexagon_scenarios_fly_mocap_and_the_papers_stay_ideal():
    # the hexagon scenarios (and what extends them) see through motion capture unless they name
    # a sensor of their own; the paper-fidelity scenarios, kinematic, and line_example3 are ideal
    own = {"hexagon_rtk": "rtk", "hexagon_uwb": "uwb", "hexagon_noise_latency": "mocap"}
    for path in shipped_files():
        sc = load_scenario(path)
        if sc.name.startswith("paper_") or sc.plant == "kinematic" or sc.name == "line_example3":
            assert sc.sensing == PRESETS["ideal"], path.name
        elif sc.name in own:
            assert sc.sensing.preset == own[sc.name], path.name
        else:
            assert sc.sensing == PRESETS["mocap"], path.name


def test_fields_given_replace_the_presets(tmp_path):
    s = _load(tmp_path, '[sensing]\npreset = "rtk"\nrate = 5\nloss = 0.25\n').sensing
    assert (s.preset, s.position_noise, s.latency, s.rate, s.loss) == ("rtk", 0.02, 0.05, 5.0, 0.25)
    s = _load(tmp_path, "[sensing]\nposition_noise = 0.004\nlatency = 0.026\n").sensing  # on the ideal preset
    assert (s.preset, s.position_noise, s.latency, s.rate, s.loss) == ("ideal", 0.004, 0.026, None, 0.0)
    assert not s.is_ideal(LAW_DT)
    assert s.sample_period(LAW_DT) == LAW_DT
    assert _load(tmp_path, "[sensing]\nrate = 25\n").sensing.sample_period(LAW_DT) == pytest.approx(0.04)


@pytest.mark.parametrize("body, field, message", [
    ('preset = "mocapp"', "sensing.preset", r"'mocapp' is not a sensing preset; did you mean 'mocap'\? "
                                            r"\(valid: ideal, mocap, rtk, uwb\)"),
    ("rates = 10", "sensing.rates", r"unknown key; did you mean 'rate'\?"),
    ("position_noise = -0.01", "sensing.position_noise", r"-0.01 is out of range \(valid: a number >= 0\)"),
    ('position_noise = "1 cm"', "sensing.position_noise", r"must be a number"),
    # (a latency is at most the run: line_example3's 8 s)
    ("latency = -0.01", "sensing.latency", r"-0.01 is out of range \(valid: a number >= 0 and <= 8\)"),
    ("latency = 25", "sensing.latency", r"25 is out of range \(valid: a number >= 0 and <= 8\)"),
    ("rate = 0", "sensing.rate", r"0 is out of range \(valid: a number > 0\)"),
    ("rate = 200", "sensing.rate", r"200 Hz is faster than the law's 100 Hz \(valid: a number > 0 and <= 100"),
    ("loss = 1", "sensing.loss", r"1 would lose every sample \(valid: a number >= 0 and < 1\)"),
    ("loss = -0.5", "sensing.loss", r"-0.5 is out of range"),
])
def test_bad_values_give_one_line_errors_naming_file_field_and_range(tmp_path, body, field, message):
    with pytest.raises(ScenarioError) as info:
        _load(tmp_path, f"[sensing]\n{body}\n")
    text = str(info.value)
    assert "\n" not in text
    assert text.startswith(f"{tmp_path / 's.toml'}: {field}: ")
    assert re.search(message, text), text


def test_a_preset_faster_than_the_law_is_refused(tmp_path):
    body = 'sample_dt = 0.02\n[rates]\nouter_dt = 0.02\n[sensing]\npreset = "mocap"\n'
    with pytest.raises(ScenarioError, match=r"s\.toml: sensing\.rate: preset 'mocap' samples at 100 Hz, faster than "
                                            r"the law's 50 Hz; set sensing\.rate \(valid: a number > 0 and <= 50"):
        _load(tmp_path, body)
    assert _load(tmp_path, body + "rate = 50\n").sensing.rate == 50.0
