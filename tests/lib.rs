//! End-to-end tests of the `batchrl` binary live in `tests/`.
