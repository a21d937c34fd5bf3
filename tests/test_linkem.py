"""fc_linkem.linkem: the clock-free impairment model (statistics of every impairment against closed-form
expectations, with fixed seeds and a fake clock), determinism, independence of the impairments'
random streams, configuration and command-line validation. No sockets."""
from __future__ import annotations

import dataclasses
import itertools
import logging
import math
import statistics
import time
from pathlib import Path

import pytest

from fc_common.schema import ConfigError, load_mapping
from fc_linkem.linkem import (COUNTER_NAMES, BurstConfig, DirectionConfig, Impairment, LinkemConfig,
                        OutageConfig, apply_args, build_parser, load_config, main, parse_url)

_log = logging.getLogger(__name__)
ROOT = Path(__file__).resolve().parent.parent


def direction(**kw) -> DirectionConfig:
    return load_mapping(DirectionConfig, kw, "(test)")


def feed(model: Impairment, n: int, spacing_s: float = 0.001, payload: bytes | None = None):
    """n datagrams (payload: 4-byte index + filler) at i * spacing_s; [(index, now, releases)]."""
    out = []
    for i in range(n):
        data = payload if payload is not None else i.to_bytes(4, "big") + bytes(28)
        now = i * spacing_s
        out.append((i, now, model.process(data, now)))
    return out


def within(value: float, expect: float, sigma: float, k: float = 5.0) -> bool:
    return abs(value - expect) <= k * sigma


def check_invariant(model: Impairment) -> None:
    c = model.counters
    assert c.received == (c.forwarded - c.duplicated + c.dropped_random + c.dropped_burst
                          + c.dropped_outage + c.dropped_throttle + c.queue_overflow)


# ---------------------------------------------------------------- pass-through
def test_defaults_pass_everything_unchanged_and_immediately():
    m = Impairment(direction())
    assert m.passthrough
    for i, now, rel in feed(m, 1000):
        assert rel == [(now, i.to_bytes(4, "big") + bytes(28))]
    assert m.counters.as_dict() == {**dict.fromkeys(COUNTER_NAMES, 0), "received": 1000, "forwarded": 1000}


# ---------------------------------------------------------------- random drop
@pytest.mark.parametrize("p", [0.01, 0.1, 0.5])
def test_random_drop_rate(p):
    n = 20_000
    m = Impairment(direction(drop=p), seed=3)
    delivered = sum(1 for _, _, rel in feed(m, n) if rel)
    dropped = n - delivered
    assert m.counters.dropped_random == dropped
    assert within(dropped, n * p, math.sqrt(n * p * (1 - p)))
    check_invariant(m)
    # independent draws: the chance that datagram i+1 is lost does not depend on datagram i
    lost = [not rel for _, _, rel in feed(Impairment(direction(drop=p), seed=4), n)]
    after_loss = [b for a, b in zip(lost, lost[1:]) if a]
    assert within(sum(after_loss) / len(after_loss), p, math.sqrt(p * (1 - p) / len(after_loss)))


def test_drop_one_and_zero():
    m = Impairment(direction(drop=1.0))
    assert all(not rel for _, _, rel in feed(m, 500))
    assert m.counters.dropped_random == 500 and m.counters.forwarded == 0


# ---------------------------------------------------------------- Gilbert–Elliott
def runs(flags: list[bool], value: bool) -> list[int]:
    return [len(list(g)) for k, g in itertools.groupby(flags) if k == value]


@pytest.mark.slow                # long: not in make test-fast
def test_gilbert_elliott_burst_lengths_and_loss_rate():
    p_gb, p_bg, n = 0.05, 0.25, 200_000
    m = Impairment(direction(burst={"p_good_bad": p_gb, "p_bad_good": p_bg}), seed=11)
    lost = [not rel for _, _, rel in feed(m, n)]
    bursts, gaps = runs(lost, True), runs(lost, False)
    # sojourn in bad: geometric with mean 1/p_bg; in good: mean 1/p_gb
    sd_burst = math.sqrt(1 - p_bg) / p_bg
    assert within(statistics.fmean(bursts), 1 / p_bg, sd_burst / math.sqrt(len(bursts)))
    assert within(statistics.fmean(gaps), 1 / p_gb, math.sqrt(1 - p_gb) / p_gb / math.sqrt(len(gaps)))
    # P(burst length 1) = p_bg, P(length >= 5) = (1 - p_bg)^4
    assert within(sum(b == 1 for b in bursts) / len(bursts), p_bg, math.sqrt(p_bg * (1 - p_bg) / len(bursts)))
    q = (1 - p_bg) ** 4
    assert within(sum(b >= 5 for b in bursts) / len(bursts), q, math.sqrt(q * (1 - q) / len(bursts)))
    # stationary loss rate p_gb / (p_gb + p_bg); losses are correlated, so a looser tolerance
    assert abs(sum(lost) / n - p_gb / (p_gb + p_bg)) < 0.01
    assert m.counters.dropped_burst == sum(lost)
    assert m.counters.dropped_random == 0
    check_invariant(m)


@pytest.mark.slow                # long: not in make test-fast
def test_gilbert_elliott_partial_loss_in_each_state():
    p_gb, p_bg, l_g, l_b, n = 0.02, 0.1, 0.01, 0.5, 200_000
    m = Impairment(direction(burst={"p_good_bad": p_gb, "p_bad_good": p_bg, "loss_good": l_g,
                                    "loss_bad": l_b}), seed=5)
    lost = sum(1 for _, _, rel in feed(m, n) if not rel)
    pi_bad = p_gb / (p_gb + p_bg)
    expect = (1 - pi_bad) * l_g + pi_bad * l_b
    assert abs(lost / n - expect) < 0.1 * expect
    assert m.counters.dropped_burst == lost


def test_gilbert_elliott_loss_is_bursty_compared_with_random_drop():
    # same mean loss rate; the burst model's loss after a loss is far more likely
    p_gb, p_bg, n = 0.02, 0.2, 100_000
    ge = [not rel for _, _, rel in feed(Impairment(direction(burst={"p_good_bad": p_gb, "p_bad_good": p_bg}),
                                                   seed=1), n)]
    rate = sum(ge) / n
    after = [b for a, b in zip(ge, ge[1:]) if a]
    assert sum(after) / len(after) == pytest.approx(1 - p_bg, abs=0.02)
    assert sum(after) / len(after) > 5 * rate


# ---------------------------------------------------------------- delay and jitter
def added(results) -> list[float]:
    return [r[0] - now for _, now, rel in results for r in rel]


def test_fixed_delay_is_exact():
    m = Impairment(direction(delay_ms=50.0))
    d = added(feed(m, 1000))
    assert all(x == pytest.approx(0.05, abs=1e-12) for x in d)
    assert m.counters.delayed == 1000 and m.counters.reordered == 0


def test_uniform_jitter_bounds_mean_and_spread():
    n = 20_000
    m = Impairment(direction(delay_ms=50.0, jitter_ms=20.0), seed=2)
    d = added(feed(m, n))
    assert 0.030 - 1e-12 <= min(d) < 0.0302 and 0.0698 < max(d) <= 0.070 + 1e-12
    sd = 0.020 / math.sqrt(3)
    assert within(statistics.fmean(d), 0.050, sd / math.sqrt(n))
    assert statistics.pstdev(d) == pytest.approx(sd, rel=0.03)


def test_normal_jitter_mean_spread_and_never_negative():
    n = 20_000
    d = added(feed(Impairment(direction(delay_ms=100.0, jitter_ms=10.0, jitter_dist="normal"), seed=9), n))
    assert within(statistics.fmean(d), 0.100, 0.010 / math.sqrt(n))
    assert statistics.pstdev(d) == pytest.approx(0.010, rel=0.03)
    # base 5 ms, sd 20 ms: about Phi(-0.25) = 40.1 % would be negative, clamped to zero
    d = added(feed(Impairment(direction(delay_ms=5.0, jitter_ms=20.0, jitter_dist="normal"), seed=9), n))
    assert min(d) >= 0.0
    phi = 0.5 * (1 + math.erf(-0.25 / math.sqrt(2)))
    assert within(sum(x == 0.0 for x in d) / n, phi, math.sqrt(phi * (1 - phi) / n))


def release_order(results) -> list[int]:
    items = [(r[0], k, i) for k, (i, _, rel) in enumerate(results) for r in rel]
    return [i for _, _, i in sorted(items)]


def overtaken(order: list[int]) -> set[int]:
    """Datagrams released after some datagram that arrived later."""
    later_seen, out = -1, set()
    for i in order:
        if i < later_seen:
            out.add(i)
        later_seen = max(later_seen, i)
    return out


def test_jitter_reorders_naturally_unless_preserve_order():
    n = 5000
    free = feed(Impairment(direction(delay_ms=50.0, jitter_ms=20.0), seed=8), n)
    assert len(overtaken(release_order(free))) > n // 2           # 1 ms spacing, ±20 ms jitter
    fifo = feed(Impairment(direction(delay_ms=50.0, jitter_ms=20.0, preserve_order=True), seed=8), n)
    rel_free = [rel[0][0] for _, _, rel in free]
    rel_fifo = [rel[0][0] for _, _, rel in fifo]
    assert release_order(fifo) == list(range(n))
    # same seed, same delay draws: FIFO release is the running maximum of the free release times
    assert rel_fifo == list(itertools.accumulate(rel_free, max))


def test_explicit_reordering_holds_back_and_is_overtaken():
    n, p = 20_000, 0.1
    m = Impairment(direction(reorder=p, reorder_ms=10.0), seed=6)
    res = feed(m, n)
    held = [i for i, now, rel in res if rel[0][0] > now]
    assert len(held) == m.counters.reordered
    assert within(len(held), n * p, math.sqrt(n * p * (1 - p)))
    held_set = set(held)
    assert all(rel[0][0] - now == pytest.approx(0.010) for i, now, rel in res if i in held_set)
    # 10 ms hold, 1 ms spacing: every held datagram is overtaken by the next unheld one (except
    # perhaps in the last 10 ms, when nothing arrives any more), and only held ones are
    early = {i for i in held if i < n - 10}
    assert early <= overtaken(release_order(res)) <= set(held)
    # and without reordering, order is kept
    assert not overtaken(release_order(feed(Impairment(direction(delay_ms=5.0), seed=6), n)))


def test_explicit_reordering_still_reorders_with_preserve_order():
    m = Impairment(direction(delay_ms=20.0, jitter_ms=5.0, preserve_order=True, reorder=0.05,
                             reorder_ms=30.0), seed=12)
    n = 5000
    res = feed(m, n)
    assert m.counters.reordered > 100
    # which ones were held: the reorder stream alone decides (same seed, reordering only)
    probe = feed(Impairment(direction(reorder=0.05, reorder_ms=30.0), seed=12), n)
    held = {i for i, now, rel in probe if rel[0][0] > now}
    assert len(held) == m.counters.reordered
    assert {i for i in held if i < n - 60} <= overtaken(release_order(res)) <= held
    unheld = [rel[0][0] for i, _, rel in res if i not in held]
    assert unheld == sorted(unheld)                   # the others keep their order


# ---------------------------------------------------------------- duplication
def test_duplication_count_and_copies():
    n, p = 20_000, 0.2
    m = Impairment(direction(duplicate=p, duplicate_gap_ms=2.0), seed=4)
    res = feed(m, n)
    dups = [rel for _, _, rel in res if len(rel) == 2]
    assert all(len(rel) in (1, 2) for _, _, rel in res)
    assert len(dups) == m.counters.duplicated
    assert within(len(dups), n * p, math.sqrt(n * p * (1 - p)))
    assert all(a[1] == b[1] and b[0] - a[0] == pytest.approx(0.002) for a, b in dups)
    assert m.counters.forwarded == n + len(dups)
    check_invariant(m)


# ---------------------------------------------------------------- corruption
def diff_positions(a: bytes, b: bytes) -> list[int]:
    assert len(a) == len(b)
    return [k for k, (x, y) in enumerate(zip(a, b)) if x != y]


@pytest.mark.parametrize("kind", ["byte", "bit"])
def test_corruption_count_and_changed_bytes(kind):
    n, p, k = 10_000, 0.3, 3
    payload = bytes(range(64))
    m = Impairment(direction(corrupt=p, corrupt_bytes=k, corrupt_kind=kind), seed=7)
    res = feed(m, n, payload=payload)
    changed = 0
    for _, _, rel in res:
        out = rel[0][1]
        pos = diff_positions(payload, out)
        if pos:
            changed += 1
            assert len(pos) == k
            if kind == "bit":
                assert all(bin(payload[q] ^ out[q]).count("1") == 1 for q in pos)
    assert changed == m.counters.corrupted
    assert within(changed, n * p, math.sqrt(n * p * (1 - p)))
    assert m.counters.forwarded == n


def test_corruption_of_short_and_empty_datagrams():
    m = Impairment(direction(corrupt=1.0, corrupt_bytes=8), seed=1)
    (_, out), = m.process(b"\x00\x01\x02", 0.0)
    assert len(diff_positions(b"\x00\x01\x02", out)) == 3        # at most its length
    assert m.process(b"", 0.0) == [(0.0, b"")]
    assert m.counters.corrupted == 1


# ---------------------------------------------------------------- outages
def test_outage_windows_drop_exactly_the_datagrams_inside():
    windows = [(1.0, 0.5), (3.0, 0.25)]
    m = Impairment(direction(outages=[{"start_s": s, "duration_s": d} for s, d in windows]))
    times = [k / 100 for k in range(500)]
    dropped = {t for t in times if not m.process(b"x", t)}
    expect = {t for t in times if any(s <= t < s + d for s, d in windows)}
    assert dropped == expect and len(expect) == 75
    assert m.counters.dropped_outage == 75 and m.counters.forwarded == 425


def test_outage_drops_datagrams_that_would_emerge_inside_it():
    m = Impairment(direction(delay_ms=50.0, outages=[{"start_s": 1.0, "duration_s": 0.5}]))
    times = [k / 100 for k in range(300)]
    passed = {t for t in times if m.process(b"x", t)}
    assert passed == {t for t in times if not 0.95 <= t < 1.5}
    assert m.counters.dropped_outage == 55


def test_outage_counted_before_other_losses():
    m = Impairment(direction(drop=1.0, outages=[{"start_s": 0.0, "duration_s": 1.0}]))
    for t in (0.0, 0.5, 1.0, 1.5):
        assert m.process(b"x", t) == []
    assert (m.counters.dropped_outage, m.counters.dropped_random) == (2, 2)


# ---------------------------------------------------------------- rate limit and queue
def test_rate_limit_serialises_and_queue_overflows():
    m = Impairment(direction(rate_bps=8000.0, queue_max=3))           # 100 bytes -> 0.1 s each
    rel = [m.process(bytes(100), 0.0) for _ in range(5)]
    assert [r[0][0] for r in rel[:3]] == pytest.approx([0.1, 0.2, 0.3])
    assert rel[3] == rel[4] == [] and m.counters.queue_overflow == 2
    (t, _), = m.process(bytes(100), 0.15)                                # one has left: room again
    assert t == pytest.approx(0.4)
    (t, _), = m.process(bytes(50), 1.0)                                  # idle link: no queueing
    assert t == pytest.approx(1.05)
    check_invariant(m)


def test_queue_limit_counts_delayed_datagrams():
    m = Impairment(direction(delay_ms=1000.0, queue_max=10))
    res = [m.process(b"x", i * 0.001) for i in range(20)]
    assert sum(1 for r in res if r) == 10 and m.counters.queue_overflow == 10
    assert m.process(b"x", 1.0) != []
    check_invariant(m)


# ---------------------------------------------------------------- determinism and independence
EVERYTHING = dict(drop=0.05, burst={"p_good_bad": 0.01, "p_bad_good": 0.3}, delay_ms=20.0, jitter_ms=10.0,
                  reorder=0.05, reorder_ms=15.0, duplicate=0.05, corrupt=0.05, corrupt_bytes=2,
                  outages=[{"start_s": 2.0, "duration_s": 0.5}], rate_bps=1e6, queue_max=25)


def test_same_seed_same_decisions_different_seed_different():
    cfg = direction(**EVERYTHING)
    a = feed(Impairment(cfg, seed=42), 5000)
    b = feed(Impairment(cfg, seed=42), 5000)
    c = feed(Impairment(cfg, seed=43), 5000)
    assert a == b
    assert a != c
    # the two directions of one seed are independent streams
    assert feed(Impairment(cfg, seed=42, direction="b_to_a"), 5000) != a


def test_every_counter_moves_with_everything_on():
    m = Impairment(direction(**EVERYTHING), seed=1)
    feed(m, 5000)
    c = m.counters.as_dict()
    # (the throttle reads MAVLink message ids, which these payloads are not: its own test below)
    assert all(c[k] > 0 for k in COUNTER_NAMES if k != "dropped_throttle"), c
    check_invariant(m)


def test_enabling_one_impairment_does_not_change_the_others_decisions():
    def lost(**kw):
        return [not rel for _, _, rel in feed(Impairment(direction(**kw), seed=5), 5000)]

    base = lost(drop=0.1)
    assert lost(drop=0.1, corrupt=0.5, duplicate=0.3, jitter_ms=5.0, reorder=0.2) == base
    ge = lost(burst={"p_good_bad": 0.05, "p_bad_good": 0.3})
    both = lost(drop=0.1, burst={"p_good_bad": 0.05, "p_bad_good": 0.3})
    assert both == [x or y for x, y in zip(base, ge)]


# ---------------------------------------------------------------- overhead of the model
def test_model_cost_per_datagram():
    data = bytes(60)
    for name, cfg in (("off", direction()), ("all on", direction(**EVERYTHING))):
        m = Impairment(cfg, seed=1)
        t0 = time.perf_counter()
        for i in range(20_000):
            m.process(data, i * 1e-4)
        us = (time.perf_counter() - t0) / 20_000 * 1e6
        # the cost is logged (and compared with a bare recv/send loop in mavlink_tests/test_linkem_proxy);
        # asserted: every datagram went through the model and was counted
        _log.info("Impairment.process, impairments %s: %.2f us per datagram", name, us)
        assert m.counters.received == 20_000


# ---------------------------------------------------------------- configuration
def test_example_config_loads():
    cfg = load_config(ROOT / "configs" / "linkem.yaml")
    assert cfg.a_to_b.drop == 0.1 and cfg.a_to_b.delay_ms == 50.0
    assert cfg.a_to_b.burst == BurstConfig(0.01, 0.25, 0.0, 1.0)
    assert cfg.b_to_a.outages == (OutageConfig(10.0, 2.0),)
    assert load_config() == LinkemConfig()


@pytest.mark.parametrize("text, key, words", [
    ("a_to_b: {drop: 1.5}\n", "a_to_b.drop", ["[0.0, 1.0]"]),
    ("b_to_a: {delay_ms: -1}\n", "b_to_a.delay_ms", ["[0.0, 60000.0] ms"]),
    ("a_to_b: {dorp: 0.1}\n", "a_to_b.dorp", ["unknown key", "drop"]),
    ("a_to_b: {burst: {p_bad_good: 2}}\n", "a_to_b.burst.p_bad_good", ["[0.0, 1.0]"]),
    ("a_to_b: {jitter_dist: gauss}\n", "a_to_b.jitter_dist", ["'uniform', 'normal'"]),
    ("a_to_b: {corrupt_bytes: 0}\n", "a_to_b.corrupt_bytes", ["[1, 65535]"]),
    ("a_to_b: {corrupt_bytes: 1.5}\n", "a_to_b.corrupt_bytes", ["integer"]),
    ("a_to_b: {outages: [{start_s: 1, duration_s: 0}]}\n", "a_to_b.outages[0].duration_s", ["(0.0, 10000000.0]"]),
    ("a_to_b: {outages: [{start_s: 1}]}\n", "a_to_b.outages[0].duration_s", ["missing"]),
    ("seed: -1\n", "seed", [">= 0", "[0,"]),
    ("a_to_b: {preserve_order: 1}\n", "a_to_b.preserve_order", ["true or false"]),
    ("a_to_b: [1, 2]\n", "a_to_b", ["mapping"]),
])
def test_config_errors_name_file_key_and_range(tmp_path, text, key, words):
    path = tmp_path / "bad.yaml"
    path.write_text(text)
    with pytest.raises(ConfigError) as ei:
        load_config(path)
    assert ei.value.source == str(path) and ei.value.key == key
    assert any(w in str(ei.value) for w in words), str(ei.value)


def test_malformed_yaml(tmp_path):
    path = tmp_path / "bad.yaml"
    path.write_text("a_to_b: {drop: [\n")
    with pytest.raises(ConfigError, match="malformed YAML"):
        load_config(path)


def parse(*argv: str):
    return apply_args(LinkemConfig(), build_parser().parse_args(list(argv)))


def test_flags_override_both_directions_then_one():
    cfg = parse("--drop", "0.1", "--ab-drop", "0.3", "--delay-ms", "50", "--jitter-ms", "20",
                "--outage", "10:2", "--ba-outage", "1:1", "--ba-outage", "5:0.5",
                "--burst-p-good-bad", "0.02", "--ab-preserve-order", "--jitter-dist", "normal",
                "--seed", "9", "--corrupt-bytes", "4")
    assert (cfg.a_to_b.drop, cfg.b_to_a.drop) == (0.3, 0.1)
    assert cfg.a_to_b.delay_ms == cfg.b_to_a.delay_ms == 50.0
    assert cfg.a_to_b.jitter_ms == cfg.b_to_a.jitter_ms == 20.0
    assert cfg.a_to_b.outages == (OutageConfig(10.0, 2.0),)
    assert cfg.b_to_a.outages == (OutageConfig(1.0, 1.0), OutageConfig(5.0, 0.5))
    assert cfg.a_to_b.burst.p_good_bad == cfg.b_to_a.burst.p_good_bad == 0.02
    assert cfg.a_to_b.preserve_order and not cfg.b_to_a.preserve_order
    assert cfg.a_to_b.jitter_dist == "normal" and cfg.b_to_a.corrupt_bytes == 4
    assert cfg.seed == 9


def test_flags_override_the_config_file(tmp_path):
    path = tmp_path / "c.yaml"
    path.write_text("a_to_b: {drop: 0.5, delay_ms: 7, outages: [{start_s: 1, duration_s: 1}]}\n")
    cfg = apply_args(load_config(path), build_parser().parse_args(["--ab-drop", "0.2", "--outage", "3:1"]))
    assert cfg.a_to_b.drop == 0.2 and cfg.a_to_b.delay_ms == 7.0
    assert cfg.a_to_b.outages == (OutageConfig(3.0, 1.0),)
    assert dataclasses.replace(cfg.b_to_a, outages=()) == DirectionConfig()


def test_out_of_range_flag_names_the_flag_and_key():
    with pytest.raises(ConfigError) as ei:
        parse("--ab-drop", "2")
    assert ei.value.source == "--ab-drop" and ei.value.key == "a_to_b.drop" and "[0.0, 1.0]" in str(ei.value)
    with pytest.raises(ConfigError) as ei:
        parse("--outage", "1:0")
    assert ei.value.source == "--outage" and "duration_s" in ei.value.key


@pytest.mark.parametrize("argv, words", [
    (["--ab-drop", "2"], ["--ab-drop", "a_to_b.drop", "[0.0, 1.0]"]),
    (["--delay-ms", "nan"], ["--delay-ms", "finite"]),
    (["--ba-queue-max", "-1"], ["--ba-queue-max", "b_to_a.queue_max"]),
])
def test_main_exits_2_on_bad_flags(caplog, argv, words):
    with caplog.at_level(logging.ERROR):
        rc = main(["--a", "udpin:127.0.0.1:0", "--b", "udpout:127.0.0.1:9", *argv])
    assert rc == 2
    assert all(w in caplog.text for w in words), caplog.text


@pytest.mark.parametrize("argv, words", [
    (["--outage", "x"], ["--outage", "START_S:DURATION_S"]),
    (["--ab-drop", "lots"], ["--ab-drop", "invalid float"]),
    (["--jitter-dist"], ["--jitter-dist"]),
])
def test_main_exits_2_on_unparsable_flags(capsys, argv, words):
    assert main(["--a", "udpin:127.0.0.1:0", "--b", "udpout:127.0.0.1:9", *argv]) == 2
    err = capsys.readouterr().err
    assert all(w in err for w in words), err


def test_main_exits_2_on_bad_config_file(tmp_path, caplog):
    path = tmp_path / "bad.yaml"
    path.write_text("b_to_a: {duplicate: 3}\n")
    with caplog.at_level(logging.ERROR):
        assert main(["--config", str(path), "--a", "udpin:127.0.0.1:0", "--b", "udpout:127.0.0.1:9"]) == 2
    assert str(path) in caplog.text and "b_to_a.duplicate" in caplog.text and "[0.0, 1.0]" in caplog.text


@pytest.mark.parametrize("argv, words", [
    ([], ["--a", "required"]),
    (["--a", "udpin:127.0.0.1:0"], ["--b", "required"]),
    (["--a", "tcp:127.0.0.1:5", "--b", "udpout:127.0.0.1:9"], ["--a", "udpin:HOST:PORT"]),
    (["--a", "udpin:127.0.0.1:0", "--b", "udpout:127.0.0.1:0"], ["--b", "1..65535"]),
    (["--a", "udpin:127.0.0.1:x", "--b", "udpout:127.0.0.1:9"], ["--a", "bad port"]),
])
def test_main_exits_2_on_bad_endpoints(caplog, argv, words):
    with caplog.at_level(logging.ERROR):
        assert main(argv) == 2
    assert all(w in caplog.text for w in words), caplog.text


def test_parse_url_forms():
    assert parse_url("udpin:127.0.0.1:14550") == ("udpin", "127.0.0.1", 14550)
    assert parse_url("udp:0.0.0.0:0") == ("udpin", "0.0.0.0", 0)
    assert parse_url("udpout:localhost:14540") == ("udpout", "localhost", 14540)
    for bad in ("127.0.0.1:5", "udpin:5", "udpin::5", "udpout:h:70000", "serial:/dev/ttyS0:57600"):
        with pytest.raises(ConfigError):
            parse_url(bad)


def test_outage_added_at_run_time_drops_from_then_on():
    # --outage-on-signal: an outage started at the moment a test chooses (SIGUSR1)
    m = Impairment(direction())
    assert m.passthrough
    assert m.process(b"x", 0.5) == [(0.5, b"x")]
    m.add_outage(1.0, 0.5)
    assert not m.passthrough
    got = {k / 10: bool(m.process(b"x", k / 10)) for k in range(5, 20)}
    assert [t for t, ok in got.items() if not ok] == [1.0, 1.1, 1.2, 1.3, 1.4]
    assert m.counters.dropped_outage == 5


# ---------------------------------------------------------------- one message throttled
def test_throttle_one_message_to_a_rate_while_the_others_flow():
    """ArduPilot behind a router: LOCAL_POSITION_NED (32) at 4 Hz, ATTITUDE_QUATERNION (31) whole;
    from 1 s for 2 s only; no random draw (the other impairments' decisions unchanged)."""
    from fc_common.mav import mavlink2 as M
    mav = M.MAVLink(None, 1, 1)
    lpos = M.MAVLink_local_position_ned_message(0, 0, 0, 0, 0, 0, 0).pack(mav)
    att = M.MAVLink_attitude_quaternion_message(0, 1, 0, 0, 0, 0, 0, 0, [0, 0, 0, 0]).pack(mav)
    m = Impairment(direction(throttles=({"msg_id": 32, "rate_hz": 4.0, "start_s": 1.0, "duration_s": 2.0},)))
    passed = {"before": 0, "during": 0, "after": 0, "att": 0}
    for k in range(400):                       # 4 s at 100 Hz
        t = k * 0.01
        phase = "before" if t < 1.0 else ("during" if t < 3.0 else "after")
        passed[phase] += bool(m.process(lpos, t))
        passed["att"] += bool(m.process(att, t))
    assert passed == {"before": 100, "during": 8, "after": 100, "att": 400}, passed
    assert m.counters.dropped_throttle == 192
    check_invariant(m)
    ap = build_parser()
    cfg = apply_args(LinkemConfig(), ap.parse_args(["--ab-throttle", "32:4", "--throttle", "31:50:5:10"]))
    assert cfg.a_to_b.throttles[0].msg_id == 32 and cfg.a_to_b.throttles[0].rate_hz == 4.0
    assert cfg.b_to_a.throttles[0].start_s == 5.0 and cfg.b_to_a.throttles[0].duration_s == 10.0
    with pytest.raises(SystemExit):
        ap.parse_args(["--throttle", "32"])
