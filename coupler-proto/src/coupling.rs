//! The coupling edge as the solvers see it: a small trait, with implementations for uncoupled
//! runs and (in later work) for iceoryx2 and for in-process coupling.
