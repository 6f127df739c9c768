"""The upper/lower computer link (docs/protocol.md).

- ``protocol``: the State and Command datagrams, encoded and decoded with strict checks;
- ``lower_rules`` / ``upper_rules``: each end's acceptance rules as a pure state machine
  (decoded datagrams, source addresses and clock readings in; decisions and counters out);
- ``udp``: the non-blocking loopback UDP transport; ``impaired``: seeded loss, delay,
  jitter, duplication, reordering and corruption, in process; ``proxy``: the same
  impairments as a UDP proxy (``stewart-dock link-proxy``).
"""
