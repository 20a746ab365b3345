//! Workspace-level tests of hamnav live in `tests/tests/`: the architecture invariants of
//! `docs/architecture.md` and end-to-end runs of the user commands.
