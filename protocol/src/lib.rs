//! The contract between anf processes (being written).
