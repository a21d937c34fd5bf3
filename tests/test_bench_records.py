"""The records bench (fc_companion/bench/records.py) measures both sides in one run."""
from __future__ import annotations

from fc_companion.bench.records import records_figures, run_records_bench


def test_records_bench_measures_flush_on_and_off_side_by_side(tmp_path):
    r = run_records_bench(blocks=2, block_ticks=20, log_dir=tmp_path)
    assert r["tick_flush_on_us"]["count"] == r["tick_flush_off_us"]["count"] == r["flush_us"]["count"] == 40
    assert r["flush_us"]["median"] > 0 and r["bytes_per_tick"] > 100      # a CSV row and the tlog frames
    assert (tmp_path / "flight.csv").stat().st_size > 0 and (tmp_path / "flight.tlog").stat().st_size > 0
    keys = {f.key for f in records_figures(r)}
    assert {"records.flush_us.median", "records.tick_flush_on_us.median", "records.tick_flush_off_us.median"} <= keys
