"""The asv (airspeed velocity) suite: ``fc-companion bench``'s figures compared between commits
(``make bench-compare BASE=<rev>``, docs/benchmarks.md). Not a product package: nothing imports it."""
