//! The coupling edge as the solvers see it: one small trait (markers out, tractions in for the
//! solid; markers in, tractions out for the fluid), like salva's `CouplingManager`.
//!
//! Implementations: [`NoCoupling`] for uncoupled runs, [`InProcess`] for a coupled loop in one
//! process (tests), and [`crate::transport::Endpoint`] over iceoryx2 for the two-process run.
//! The solvers never see the transport. Every call returns a `Result`, and every message is
//! checked for its step number.
//!
//! The explicit coupled step of SPEC §3, as the two sides call it:
//!
//! ```
//! use coupler_proto::coupling::{Coupling, InProcess, StepInfo};
//! use coupler_proto::messages::{Marker, Traction};
//! let (mut solid_end, mut fluid_end) = InProcess::pair();
//! let step = StepInfo { step: 0, time: 0.0, dt: 1e-3 };
//! solid_end.send_markers(&step, &[Marker { id: 7, ..Default::default() }])?;   // 1.
//! let mut markers = Vec::new();
//! fluid_end.recv_markers(&step, &mut markers)?;                                 // 2. fluid
//! fluid_end.send_tractions(&step, &[Traction { id: 7, ..Default::default() }])?; //    advances
//! let mut tractions = Vec::new();
//! solid_end.recv_tractions(&step, &mut tractions)?;                             // 3. solid
//! assert_eq!(tractions[0].id, 7);                                               //    advances
//! # Ok::<(), coupler_proto::coupling::CouplingError>(())
//! ```

use crate::messages::{Marker, Traction};
use std::sync::{Arc, Condvar, Mutex};
use std::time::{Duration, Instant};

/// The step a coupling call belongs to.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StepInfo {
    /// n, the coupled step (t_n -> t_{n+1}).
    pub step: u64,
    /// t_n.
    pub time: f64,
    /// dt of step n.
    pub dt: f64,
}

/// Why a coupling call failed.
#[derive(Debug, thiserror::Error)]
pub enum CouplingError {
    /// The launcher told this solver to stop while it waited for its peer.
    #[error("stopped by the launcher while waiting for {what}")]
    Stopped {
        /// What was awaited.
        what: String,
    },
    /// Nothing arrived in time.
    #[error("no {what} within the deadline of {waited_s:.1} s: the peer is gone or hung")]
    Deadline {
        /// What was awaited.
        what: String,
        /// Seconds waited.
        waited_s: f64,
    },
    /// A peer of this run died (its resources were cleaned up).
    #[error("a peer of this run died while waiting for {what}")]
    PeerDied {
        /// What was awaited.
        what: String,
    },
    /// The launcher that started this solver is gone.
    #[error("the launcher (pid {ppid}) is gone")]
    LauncherGone {
        /// The launcher's pid at start.
        ppid: u32,
    },
    /// A message of another protocol version or another run.
    #[error("protocol mismatch: {0}")]
    Protocol(String),
    /// A message for another step than expected.
    #[error("{what} for step {got} arrived while step {expected} was expected")]
    StepMismatch {
        /// The kind of message.
        what: String,
        /// The step expected.
        expected: u64,
        /// The step received.
        got: u64,
    },
    /// The process received SIGINT or SIGTERM.
    #[error("interrupted by {0}")]
    Interrupted(&'static str),
    /// Nothing to receive where a message must already be there (in-process coupling).
    #[error("no {what} for step {step} was sent")]
    Missing {
        /// The kind of message.
        what: String,
        /// The step.
        step: u64,
    },
    /// This end may not make this call (e.g. the fluid sending markers).
    #[error("the {role} end cannot {call}")]
    WrongRole {
        /// This end's role.
        role: &'static str,
        /// The call.
        call: &'static str,
    },
    /// The transport failed.
    #[error("transport: {0}")]
    Transport(String),
}

/// What [`Coupling::recv_markers`] received.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum MarkersIn {
    /// The step's markers, now in `out`.
    New,
    /// The solid's word that its markers are those of the last markers it sent, bit for bit
    /// ([`Coupling::send_markers_again`]): `out` still holds them, untouched.
    Again,
}

/// The coupling edge: markers out and tractions in (solid), markers in and tractions out
/// (fluid). Calls of one step come in the order of SPEC §3: `send_markers` (or
/// `send_markers_again`), `recv_markers`, `send_tractions`, `recv_tractions`.
pub trait Coupling {
    /// Solid: publishes the interface markers at t_n of step `s.step`.
    fn send_markers(&mut self, s: &StepInfo, markers: &[Marker]) -> Result<(), CouplingError>;
    /// Solid: says that the markers of step `s.step` are the `count` markers it sent last, bit
    /// for bit (a solid held fixed), without sending them. Never a solver's obligation: sending
    /// the markers in full is always right.
    fn send_markers_again(&mut self, s: &StepInfo, count: usize) -> Result<(), CouplingError>;
    /// Fluid: receives the markers of step `s.step` into `out` (cleared first), or the word that
    /// they are those `out` holds from the last receive ([`MarkersIn::Again`]: `out` is left as
    /// it is; a count other than `out`'s is an error).
    fn recv_markers(
        &mut self,
        s: &StepInfo,
        out: &mut Vec<Marker>,
    ) -> Result<MarkersIn, CouplingError>;
    /// Fluid: publishes the tractions of step `s.step`, one per marker, in the markers' order.
    fn send_tractions(&mut self, s: &StepInfo, tractions: &[Traction])
    -> Result<(), CouplingError>;
    /// Solid: receives the tractions of step `s.step` into `out` (cleared first).
    fn recv_tractions(
        &mut self,
        s: &StepInfo,
        out: &mut Vec<Traction>,
    ) -> Result<(), CouplingError>;
}

/// No coupling: an uncoupled run. Markers go nowhere; the fluid receives no markers; the solid
/// receives a zero traction for each marker it last sent.
#[derive(Debug, Default, Clone)]
pub struct NoCoupling {
    last_ids: Vec<u64>,
}

impl Coupling for NoCoupling {
    fn send_markers(&mut self, _s: &StepInfo, markers: &[Marker]) -> Result<(), CouplingError> {
        self.last_ids.clear();
        self.last_ids.extend(markers.iter().map(|m| m.id));
        Ok(())
    }
    fn send_markers_again(&mut self, _s: &StepInfo, count: usize) -> Result<(), CouplingError> {
        check_again("markers", count, self.last_ids.len())
    }
    fn recv_markers(
        &mut self,
        _s: &StepInfo,
        out: &mut Vec<Marker>,
    ) -> Result<MarkersIn, CouplingError> {
        out.clear();
        Ok(MarkersIn::New)
    }
    fn send_tractions(&mut self, _s: &StepInfo, _t: &[Traction]) -> Result<(), CouplingError> {
        Ok(())
    }
    fn recv_tractions(
        &mut self,
        _s: &StepInfo,
        out: &mut Vec<Traction>,
    ) -> Result<(), CouplingError> {
        out.clear();
        out.extend(self.last_ids.iter().map(|&id| Traction {
            id,
            ..Default::default()
        }));
        Ok(())
    }
}

/// A message of one step in the mailbox.
type Slot<T> = Option<(StepInfo, Vec<T>)>;

#[derive(Debug, Default)]
struct Mailbox {
    markers: Slot<Marker>,
    /// The markers in `markers` are a repeat ([`Coupling::send_markers_again`]).
    markers_again: bool,
    tractions: Slot<Traction>,
    /// An end has failed ([`InProcess::close`]): a receive with nothing to take fails at once.
    closed: bool,
}

/// In-process coupling: two ends sharing one mailbox, for a coupled loop that calls both
/// solver libraries in one process. It checks the step numbers exactly as the iceoryx2
/// transport does, so a loop that passes here keeps the order there.
///
/// [`InProcess::pair`] never waits (a receive with nothing sent is an error: one thread calls
/// both ends in order); [`InProcess::threaded_pair`] waits for the peer's message of the step,
/// up to a deadline, so that each solver's whole step can run on its own thread.
#[derive(Debug, Clone, Default)]
pub struct InProcess {
    mailbox: Arc<(Mutex<Mailbox>, Condvar)>,
    wait: Duration,
}

impl InProcess {
    /// Two ends of one mailbox: (solid end, fluid end). Either end may make any call.
    pub fn pair() -> (InProcess, InProcess) {
        let a = InProcess::default();
        let b = a.clone();
        (a, b)
    }

    /// Two ends whose receives wait up to `wait` for the peer's message of the step.
    pub fn threaded_pair(wait: Duration) -> (InProcess, InProcess) {
        let a = InProcess {
            wait,
            ..Default::default()
        };
        let b = a.clone();
        (a, b)
    }

    /// Says that this end's solver failed: the peer's receives that find nothing fail at once
    /// ([`CouplingError::PeerDied`]) instead of waiting out their deadline.
    pub fn close(&self) {
        self.put(|m| m.closed = true);
    }

    fn put<R>(&self, f: impl FnOnce(&mut Mailbox) -> R) -> R {
        let (lock, bell) = &*self.mailbox;
        let r = f(&mut lock.lock().expect("the mailbox lock"));
        bell.notify_all();
        r
    }

    /// Waits until `slot` holds a message of step `s.step` or later (or the wait is over),
    /// then copies it out, unless `again` says it repeats the last one (then `out` holds it).
    fn take<T: Copy>(
        &self,
        what: &str,
        s: &StepInfo,
        slot: fn(&Mailbox) -> (&Slot<T>, bool),
        out: &mut Vec<T>,
    ) -> Result<MarkersIn, CouplingError> {
        let (lock, bell) = &*self.mailbox;
        let t0 = Instant::now();
        let mut m = lock.lock().expect("the mailbox lock");
        loop {
            let ready = slot(&m).0.as_ref().is_some_and(|(i, _)| i.step >= s.step);
            if !ready && m.closed {
                return Err(CouplingError::PeerDied { what: what.into() });
            }
            let left = self.wait.saturating_sub(t0.elapsed());
            if ready || left.is_zero() {
                break;
            }
            m = bell.wait_timeout(m, left).expect("the mailbox lock").0;
        }
        let (Some((info, buf)), again) = slot(&m) else {
            return Err(if self.wait.is_zero() {
                CouplingError::Missing {
                    what: what.into(),
                    step: s.step,
                }
            } else {
                CouplingError::Deadline {
                    what: what.into(),
                    waited_s: t0.elapsed().as_secs_f64(),
                }
            });
        };
        check_step(what, s, info)?;
        if again {
            check_again(what, buf.len(), out.len())?;
            return Ok(MarkersIn::Again);
        }
        out.clear();
        out.extend_from_slice(buf);
        Ok(MarkersIn::New)
    }
}

/// A repeat of `count` records where the receiver holds `held`: the same count or an error.
pub(crate) fn check_again(what: &str, count: usize, held: usize) -> Result<(), CouplingError> {
    if count != held {
        return Err(CouplingError::Protocol(format!(
            "{what} again: {count} of them, but the last {what} were {held}"
        )));
    }
    Ok(())
}

fn check_step(what: &str, s: &StepInfo, got: &StepInfo) -> Result<(), CouplingError> {
    if got.step != s.step {
        return Err(CouplingError::StepMismatch {
            what: what.into(),
            expected: s.step,
            got: got.step,
        });
    }
    Ok(())
}

impl Coupling for InProcess {
    fn send_markers(&mut self, s: &StepInfo, markers: &[Marker]) -> Result<(), CouplingError> {
        self.put(|m| {
            let (info, buf) = m.markers.get_or_insert_with(|| (*s, Vec::new()));
            *info = *s;
            buf.clear();
            buf.extend_from_slice(markers);
            m.markers_again = false;
        });
        Ok(())
    }
    fn send_markers_again(&mut self, s: &StepInfo, count: usize) -> Result<(), CouplingError> {
        self.put(|m| {
            let Some((info, buf)) = &mut m.markers else {
                return Err(CouplingError::Protocol(
                    "markers again, but no markers were sent before".into(),
                ));
            };
            check_again("markers", count, buf.len())?;
            *info = *s;
            m.markers_again = true;
            Ok(())
        })
    }
    fn recv_markers(
        &mut self,
        s: &StepInfo,
        out: &mut Vec<Marker>,
    ) -> Result<MarkersIn, CouplingError> {
        self.take("markers", s, |m| (&m.markers, m.markers_again), out)
    }
    fn send_tractions(&mut self, s: &StepInfo, t: &[Traction]) -> Result<(), CouplingError> {
        self.put(|m| {
            let (info, buf) = m.tractions.get_or_insert_with(|| (*s, Vec::new()));
            *info = *s;
            buf.clear();
            buf.extend_from_slice(t);
        });
        Ok(())
    }
    fn recv_tractions(
        &mut self,
        s: &StepInfo,
        out: &mut Vec<Traction>,
    ) -> Result<(), CouplingError> {
        self.take("tractions", s, |m| (&m.tractions, false), out)
            .map(|_| ())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn step(n: u64) -> StepInfo {
        StepInfo {
            step: n,
            time: n as f64 * 0.1,
            dt: 0.1,
        }
    }

    #[test]
    fn in_process_refuses_a_stale_step_and_a_missing_message() {
        let (mut s, mut f) = InProcess::pair();
        let mut out = Vec::new();
        assert!(matches!(
            f.recv_markers(&step(0), &mut out),
            Err(CouplingError::Missing { step: 0, .. })
        ));
        s.send_markers(&step(0), &[Marker::default(); 3]).unwrap();
        f.recv_markers(&step(0), &mut out).unwrap();
        assert_eq!(out.len(), 3);
        let err = f.recv_markers(&step(1), &mut out).unwrap_err();
        assert!(matches!(
            err,
            CouplingError::StepMismatch {
                expected: 1,
                got: 0,
                ..
            }
        ));
        assert_eq!(
            err.to_string(),
            "markers for step 0 arrived while step 1 was expected"
        );
    }

    #[test]
    fn markers_again_leave_the_receivers_copy_and_a_wrong_count_is_refused() {
        let (mut s, mut f) = InProcess::pair();
        assert!(
            s.send_markers_again(&step(0), 0).is_err(),
            "a repeat before any markers"
        );
        let m: Vec<Marker> = (0..3)
            .map(|i| Marker {
                id: 10 + i,
                ..Default::default()
            })
            .collect();
        let mut out = Vec::new();
        s.send_markers(&step(0), &m).unwrap();
        assert_eq!(f.recv_markers(&step(0), &mut out).unwrap(), MarkersIn::New);
        assert_eq!(out, m);
        // Step 1: the same markers again; the receiver's copy is left as it is.
        s.send_markers_again(&step(1), 3).unwrap();
        out[1].id = 99;
        assert_eq!(
            f.recv_markers(&step(1), &mut out).unwrap(),
            MarkersIn::Again
        );
        assert_eq!(out.iter().map(|m| m.id).collect::<Vec<_>>(), [10, 99, 12]);
        // A repeat is of a step too, and of the count sent last, on both ends.
        assert!(matches!(
            f.recv_markers(&step(2), &mut out),
            Err(CouplingError::StepMismatch {
                expected: 2,
                got: 1,
                ..
            })
        ));
        let err = s.send_markers_again(&step(2), 4).unwrap_err();
        assert_eq!(
            err.to_string(),
            "protocol mismatch: markers again: 4 of them, but the last markers were 3"
        );
        s.send_markers_again(&step(2), 3).unwrap();
        out.pop();
        assert!(f.recv_markers(&step(2), &mut out).is_err());
        // New markers after a repeat are copied again.
        s.send_markers(&step(3), &m[..2]).unwrap();
        assert_eq!(f.recv_markers(&step(3), &mut out).unwrap(), MarkersIn::New);
        assert_eq!(out, m[..2]);
    }

    #[test]
    fn no_coupling_answers_zero_tractions_for_the_markers_sent() {
        let mut c = NoCoupling::default();
        let m: Vec<Marker> = (0..4)
            .map(|i| Marker {
                id: 10 + i,
                ..Default::default()
            })
            .collect();
        c.send_markers(&step(0), &m).unwrap();
        let mut t = Vec::new();
        c.recv_tractions(&step(0), &mut t).unwrap();
        assert_eq!(t.iter().map(|t| t.id).collect::<Vec<_>>(), [10, 11, 12, 13]);
        assert!(t.iter().all(|t| t.force == [0.0; 3]));
        let mut mk = vec![Marker::default()];
        c.recv_markers(&step(0), &mut mk).unwrap();
        assert!(mk.is_empty());
    }
}
