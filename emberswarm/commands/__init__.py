"""The commands of `emberswarm`, one module each; emberswarm/cli.py is their table.

A command module declares ``add_arguments(parser)`` (its flags: shared ones from emberswarm.flags, its own
beside them) and ``run(args) -> int`` (its handler, returning the exit code).  Only the module of the command
asked for is imported, so each imports what it runs at its top; `emberswarm agent` alone loads its node inside
its handler, after it has pinned BLAS to one thread (numpy reads that only when it loads;
tests/emberswarm/test_cli_contract.py checks).  The experiments and benches are sub-choices with a table of
their own (:mod:`.experiment`, :mod:`.bench`).
"""
