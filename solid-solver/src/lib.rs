//! Peridynamic solid with fracture, contact and interface detection (SPEC §2).
#![warn(missing_docs)]
