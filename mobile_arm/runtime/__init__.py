"""Runtime layer: the onboard daemon (control loop, state machine, watchdogs, safe stops) and
the simulated world of `mobile-arm run --sim`.

`config` (the `[daemon]` section), `states` (state machine, exit codes, JSON event log),
`safety` (command gate, supervisor thread), `camera` (perception thread), `daemon` (the loop),
`world` (simulators on pseudo-terminals, true state, synthetic camera).
"""
