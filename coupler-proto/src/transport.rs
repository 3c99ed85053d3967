//! The two-process transport over iceoryx2 0.10: services, the solver [`Endpoint`] and the
//! launcher's [`Supervisor`].
//!
//! # Isolation
//!
//! Every run has a [`RunId`]. [`iox_config`] gives each run its own iceoryx2 root directory
//! (`/tmp/fsi-iox2/<run id>/`) and file prefix (`fsi<run id>_`), and every service name starts
//! with `fsi/<run id>/`, so two runs (or two tests) on one machine never see each other.
//! [`remove_run_files`] deletes what a run left; [`run_files`] lists it.
//!
//! # Services (all under `fsi/<run id>/`)
//!
//! | name | pattern | payload | user header | from -> to |
//! | --- | --- | --- | --- | --- |
//! | `markers` | publish-subscribe | `[Marker]` (dynamic slice) | `Header` | solid -> fluid |
//! | `tractions` | publish-subscribe | `[Traction]` (dynamic slice) | `Header` | fluid -> solid |
//! | `control/fluid`, `control/solid` | publish-subscribe | `Control` | none | launcher -> solver |
//! | `status` | publish-subscribe | `Status` | none | solvers -> launcher |
//! | `bell/launcher`, `bell/fluid`, `bell/solid` | event | - | - | anyone -> owner |
//!
//! Type names (iceoryx2 checks them): `fsi.Marker`, `fsi.Traction`, `fsi.Header`,
//! `fsi.Control`, `fsi.Status`. Publish-subscribe services: history 0, subscriber buffer
//! [`BUFFER`], one publisher (two for `status`), one subscriber. After every send the sender
//! notifies the receiver's bell with [`EVENT_MESSAGE`]; a bell also fires [`EVENT_DEAD`] when a
//! notifier of a dead process is cleaned up. A receiver wakes on its bell, never spins.
//!
//! # Protocol
//!
//! 1. The launcher creates its ports, then starts both solvers. Each solver creates all its
//!    ports (subscribers and listener first), then sends `Status{report: READY}` with its
//!    protocol version (the handshake: nothing is sent to a port that does not exist yet).
//!    The launcher refuses a READY of another protocol version.
//! 2. For each step n the launcher sends `Control{STEP, n, t_n, dt, flags}` to both. The solid
//!    publishes the markers of step n; the fluid waits for them, advances, publishes the
//!    tractions of step n; the solid waits for them and advances in R sub-steps. Each answers
//!    `Status{DONE, answers: STEP}`.
//! 3. `Control{OUTPUT}` / `CHECKPOINT` between steps; `Control{STOP}` at the end.
//! 4. A solver that fails sends `Status{FAILED, message}` and exits non-zero.
//!
//! Every received message is checked: protocol version, run id, kind, and step number.
//! Every wait has a deadline, and a solver also notices its launcher's death (its parent pid
//! changes) within [`POLL`].

use crate::coupling::{Coupling, CouplingError, MarkersIn, StepInfo, check_again};
use crate::messages::{
    Control, Header, Marker, PROTOCOL_VERSION, Status, Traction, command, kind, report, role,
    role_name,
};
use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use std::fmt;
use std::path::PathBuf;
use std::time::{Duration, Instant};

/// The iceoryx2 service flavour used: inter-process, single-threaded ports.
pub type Ipc = ipc::Service;

/// Bell event: a message waits in one of the receiver's subscribers.
pub const EVENT_MESSAGE: usize = 1;
/// Bell event: a notifier of a dead process was cleaned up (a peer died).
pub const EVENT_DEAD: usize = 2;
/// Subscriber buffer of every publish-subscribe service.
pub const BUFFER: usize = 4;
/// The longest a wait sleeps before it checks signals and its parent again.
pub const POLL: Duration = Duration::from_millis(250);
/// How long a solver whose peer died waits for the launcher's STOP before it reports the
/// death itself.
pub const DEATH_GRACE: Duration = Duration::from_millis(300);

/// How much longer than the step deadline a solver waits for its peer's data before it gives
/// up on its own (the launcher names the frozen one first).
pub const DATA_GRACE: Duration = Duration::from_secs(2);
/// The root directory under which each run gets its own iceoryx2 root.
pub const IOX_ROOT: &str = "/tmp/fsi-iox2";

/// The id of one coupled run, shown as 16 hex digits.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct RunId(pub u64);

impl RunId {
    /// A fresh id from the clock and the process id.
    pub fn new_unique() -> RunId {
        let t = std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map(|d| d.as_nanos() as u64)
            .unwrap_or(0);
        // Time and pid mixed, so that ids of runs started together differ.
        RunId(crate::rng::SplitMix64::new(t ^ ((std::process::id() as u64) << 40)).next_u64())
    }

    /// Parses the 16 hex digit form.
    pub fn parse(s: &str) -> Result<RunId, String> {
        if s.len() != 16 {
            return Err(format!(
                "run id {s:?}: expected 16 hexadecimal digits, got {} characters",
                s.len()
            ));
        }
        u64::from_str_radix(s, 16)
            .map(RunId)
            .map_err(|e| format!("run id {s:?}: expected 16 hexadecimal digits ({e})"))
    }

    /// The prefix of every service name of this run.
    pub fn service_prefix(&self) -> String {
        format!("fsi/{self}")
    }

    /// This run's iceoryx2 root directory.
    pub fn root(&self) -> PathBuf {
        PathBuf::from(format!("{IOX_ROOT}/{self}"))
    }

    /// This run's iceoryx2 file prefix.
    pub fn file_prefix(&self) -> String {
        format!("fsi{self}_")
    }
}

impl fmt::Display for RunId {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{:016x}", self.0)
    }
}

fn terr(context: &str, e: impl fmt::Debug) -> CouplingError {
    CouplingError::Transport(format!("{context}: {e:?}"))
}

/// The iceoryx2 configuration of a run: its own root directory and file prefix.
pub fn iox_config(run: RunId) -> Result<Config, CouplingError> {
    let mut c = Config::default();
    c.global.prefix =
        FileName::new(run.file_prefix().as_bytes()).map_err(|e| terr("iceoryx2 prefix", e))?;
    let root = format!("{}/", run.root().display());
    c.global
        .set_root_path(&Path::new(root.as_bytes()).map_err(|e| terr("iceoryx2 root", e))?);
    Ok(c)
}

fn service_name(run: RunId, tail: &str) -> Result<ServiceName, CouplingError> {
    ServiceName::new(&format!("{}/{tail}", run.service_prefix()))
        .map_err(|e| terr("service name", e))
}

/// Every file this run has in /dev/shm and under its iceoryx2 root.
pub fn run_files(run: RunId) -> Vec<PathBuf> {
    let mut files = Vec::new();
    let prefix = run.file_prefix();
    if let Ok(dir) = std::fs::read_dir("/dev/shm") {
        for e in dir.flatten() {
            if e.file_name().to_string_lossy().starts_with(&prefix) {
                files.push(e.path());
            }
        }
    }
    fn walk(p: &std::path::Path, out: &mut Vec<PathBuf>) {
        if let Ok(dir) = std::fs::read_dir(p) {
            for e in dir.flatten() {
                let path = e.path();
                if path.is_dir() {
                    walk(&path, out);
                } else {
                    out.push(path);
                }
            }
        }
    }
    walk(&run.root(), &mut files);
    files
}

/// Removes every file of this run (call once all its processes are gone).
pub fn remove_run_files(run: RunId) {
    for f in run_files(run) {
        if f.starts_with("/dev/shm") {
            let _ = std::fs::remove_file(&f);
        }
    }
    let _ = std::fs::remove_dir_all(run.root());
    let _ = std::fs::remove_file(owner_file(run));
}

/// The file naming the pid of the launcher that owns a run: `IOX_ROOT/<run id>.owner`.
pub fn owner_file(run: RunId) -> PathBuf {
    PathBuf::from(format!("{IOX_ROOT}/{run}.owner"))
}

/// Whether process `pid` runs: it exists (signal 0) and is not a zombie (an exited process
/// its parent has not reaped, as a solver of a killed launcher may stay a while).
pub fn pid_alive(pid: i32) -> bool {
    // SAFETY: kill(2) with signal 0 only checks that the process exists.
    let exists = pid > 0 && unsafe { libc::kill(pid, 0) } == 0;
    exists
        && std::fs::read_to_string(format!("/proc/{pid}/stat"))
            .map(|st| !st.rsplit(") ").next().unwrap_or("").starts_with('Z'))
            .unwrap_or(true)
}

/// Adds a solver's pid to the owner file of `run` (after the launcher's own): a run is stale
/// only once its launcher and every solver it started are gone.
pub fn record_child(run: RunId, pid: u32) -> std::io::Result<()> {
    use std::io::Write;
    let mut f = std::fs::OpenOptions::new()
        .append(true)
        .open(owner_file(run))?;
    write!(f, " {pid}")
}

/// Removes the files of every run whose launcher is dead (killed with -9, so it could not clean
/// up) and whose solvers are gone too: found by the pids in its owner file (a solver outlives
/// its killed launcher by up to a poll, 250 ms, and may write its run's files meanwhile).
/// Returns those runs with their launchers' pids.
pub fn remove_stale_runs() -> Vec<(RunId, i32)> {
    let mut removed = Vec::new();
    for e in std::fs::read_dir(IOX_ROOT).into_iter().flatten().flatten() {
        let name = e.file_name().to_string_lossy().into_owned();
        let Some(id) = name.strip_suffix(".owner") else {
            continue;
        };
        let Ok(run) = RunId::parse(id) else {
            continue;
        };
        let pids: Vec<i32> = std::fs::read_to_string(e.path())
            .unwrap_or_default()
            .split_whitespace()
            .map(|t| t.parse().unwrap_or(0))
            .collect();
        if !pids.iter().any(|&p| pid_alive(p)) {
            remove_run_files(run);
            removed.push((run, pids.first().copied().unwrap_or(0)));
        }
    }
    removed
}

/// Free bytes in /dev/shm (statvfs).
pub fn shm_free_bytes() -> Option<u64> {
    let path = std::ffi::CString::new("/dev/shm").ok()?;
    let mut st: libc::statvfs = unsafe { std::mem::zeroed() };
    // SAFETY: `path` is a valid C string and `st` a valid out-pointer.
    let rc = unsafe { libc::statvfs(path.as_ptr(), &mut st) };
    if rc != 0 {
        return None;
    }
    Some(st.f_bavail as u64 * st.f_frsize as u64)
}

/// Bytes of shared memory a run with `markers` interface markers is expected to use: both
/// slices with their buffers, doubled for growth as cracks open, plus 16 MiB of management.
pub fn shm_estimate(markers: usize) -> u64 {
    let per = (std::mem::size_of::<Marker>() + std::mem::size_of::<Traction>()) as u64;
    2 * (BUFFER as u64 + 3) * per * markers.max(1) as u64 + (16 << 20)
}

/// Refuses when /dev/shm has less than `needed` bytes free (a Docker container has 64 MB by
/// default, and a segment that does not fit kills the process with SIGBUS).
pub fn check_shm(needed: u64) -> Result<(), String> {
    match shm_free_bytes() {
        None => Err("/dev/shm is not available: iceoryx2 needs a tmpfs there".into()),
        Some(free) if free < needed => Err(format!(
            "/dev/shm has {:.1} MiB free, this run needs about {:.1} MiB: enlarge it \
             (docker run --shm-size=1g, or mount -o remount,size=1G /dev/shm)",
            free as f64 / 1048576.0,
            needed as f64 / 1048576.0
        )),
        Some(_) => Ok(()),
    }
}

struct Bell {
    _service: iceoryx2::service::port_factory::event::PortFactory<Ipc>,
}

fn bell_service(
    node: &Node<Ipc>,
    run: RunId,
    owner: &str,
) -> Result<iceoryx2::service::port_factory::event::PortFactory<Ipc>, CouplingError> {
    node.service_builder(&service_name(run, &format!("bell/{owner}"))?)
        .event()
        .max_notifiers(4)
        .max_listeners(2)
        .max_nodes(4)
        .event_id_max_value(4)
        .notifier_dead_event(EventId::new(EVENT_DEAD))
        .disable_notifier_created_event()
        .disable_notifier_dropped_event()
        .open_or_create()
        .map_err(|e| terr(&format!("bell/{owner}"), e))
}

fn notifier_to(
    node: &Node<Ipc>,
    run: RunId,
    owner: &str,
) -> Result<(Notifier<Ipc>, Bell), CouplingError> {
    let s = bell_service(node, run, owner)?;
    let n = s
        .notifier_builder()
        .default_event_id(EventId::new(EVENT_MESSAGE))
        .create()
        .map_err(|e| terr(&format!("notifier of bell/{owner}"), e))?;
    Ok((n, Bell { _service: s }))
}

macro_rules! pubsub {
    ($node:expr, $name:expr, $ty:ty, $pubs:expr) => {
        $node
            .service_builder(&$name)
            .publish_subscribe::<$ty>()
            .max_publishers($pubs)
            .max_subscribers(1)
            .max_nodes(4)
            .history_size(0)
            .subscriber_max_buffer_size(BUFFER)
            .subscriber_max_borrowed_samples(1)
            .enable_safe_overflow(true)
            .open_or_create()
    };
}

macro_rules! slice_pubsub {
    ($node:expr, $name:expr, $ty:ty) => {
        $node
            .service_builder(&$name)
            .publish_subscribe::<[$ty]>()
            .user_header::<Header>()
            .max_publishers(1)
            .max_subscribers(1)
            .max_nodes(4)
            .history_size(0)
            .subscriber_max_buffer_size(BUFFER)
            .subscriber_max_borrowed_samples(1)
            .enable_safe_overflow(true)
            .open_or_create()
    };
}

fn check_header(h: &Header, run: RunId, expect_kind: u32, what: &str) -> Result<(), CouplingError> {
    if h.protocol != PROTOCOL_VERSION {
        return Err(CouplingError::Protocol(format!(
            "{what} of protocol version {}, this program speaks version {PROTOCOL_VERSION}",
            h.protocol
        )));
    }
    if h.run_id != run.0 {
        return Err(CouplingError::Protocol(format!(
            "{what} of run {:016x} arrived in run {run}",
            h.run_id
        )));
    }
    if h.kind != expect_kind {
        return Err(CouplingError::Protocol(format!(
            "{what}: message kind {} where {expect_kind} was expected",
            h.kind
        )));
    }
    Ok(())
}

fn wait_err(e: iceoryx2::port::listener::ListenerWaitError) -> CouplingError {
    match e {
        iceoryx2::port::listener::ListenerWaitError::InterruptSignal => {
            CouplingError::Interrupted(last_signal_name().unwrap_or("SIGINT or SIGTERM"))
        }
        other => terr("bell wait", other),
    }
}

/// The SIGINT or SIGTERM iceoryx2's handler recorded since the last look, by name (reading
/// it clears it). `Node::wait` would consume it and report both as one "termination request".
fn last_signal_name() -> Option<&'static str> {
    use iceoryx2_bb_posix::signal::{NonFatalFetchableSignal, SignalHandler};
    match SignalHandler::last_signal() {
        Some(NonFatalFetchableSignal::Interrupt) => Some("SIGINT"),
        Some(NonFatalFetchableSignal::Terminate) => Some("SIGTERM"),
        _ => None,
    }
}

fn signal_check(node: &Node<Ipc>) -> Result<(), CouplingError> {
    if let Some(sig) = last_signal_name() {
        return Err(CouplingError::Interrupted(sig));
    }
    match node.wait(Duration::ZERO) {
        Ok(()) => Ok(()),
        Err(NodeWaitFailure::Interrupt) | Err(NodeWaitFailure::TerminationRequest) => Err(
            CouplingError::Interrupted(last_signal_name().unwrap_or("SIGINT or SIGTERM")),
        ),
    }
}

use iceoryx2::node::NodeWaitFailure;

/// What a solver endpoint is told at start.
#[derive(Debug, Clone)]
pub struct EndpointOptions {
    /// This run.
    pub run: RunId,
    /// [`role::FLUID`] or [`role::SOLID`].
    pub role: u32,
    /// Longest wait for any message once running (`coupling.step_deadline_s`).
    pub deadline: Duration,
    /// The expected number of interface markers (sizes the slices; more still works, with
    /// one slow re-allocation).
    pub expected_markers: usize,
    /// The protocol version written into this end's headers: [`PROTOCOL_VERSION`] except in
    /// tests of the refusal.
    pub protocol: u32,
}

/// A solver's end of the run: control in, status out, and the data ports of its role. It
/// implements [`Coupling`].
pub struct Endpoint {
    opts: EndpointOptions,
    node: Node<Ipc>,
    listener: Listener<Ipc>,
    to_launcher: Notifier<Ipc>,
    to_peer: Notifier<Ipc>,
    control: Subscriber<Ipc, Control, ()>,
    status: Publisher<Ipc, Status, ()>,
    markers_pub: Option<Publisher<Ipc, [Marker], Header>>,
    markers_sub: Option<Subscriber<Ipc, [Marker], Header>>,
    tractions_pub: Option<Publisher<Ipc, [Traction], Header>>,
    tractions_sub: Option<Subscriber<Ipc, [Traction], Header>>,
    _bells: Vec<Bell>,
    ppid: u32,
    /// The next step a STEP command may carry (None before the first).
    next_step: Option<u64>,
    wait_s: f64,
    /// The step of the last command received.
    pub current: StepInfo,
}

/// Why a wait on the bell ended.
enum Wake {
    Message,
    Timeout,
    Dead,
}

impl Endpoint {
    /// Creates the node and every port of this role, listener and subscribers first. Sends
    /// nothing: call [`Endpoint::send_ready`] once set up.
    pub fn connect(opts: EndpointOptions) -> Result<Endpoint, CouplingError> {
        let run = opts.run;
        let config = iox_config(run)?;
        let me = role_name(opts.role);
        let peer = match opts.role {
            role::FLUID => "solid",
            role::SOLID => "fluid",
            _ => {
                return Err(CouplingError::Protocol(format!(
                    "unknown role {}",
                    opts.role
                )));
            }
        };
        let node = NodeBuilder::new()
            .name(&NodeName::new(me).map_err(|e| terr("node name", e))?)
            .config(&config)
            .create::<Ipc>()
            .map_err(|e| terr("node", e))?;
        // Listener and subscribers first: nothing may be sent to a port that does not exist.
        let own_bell = bell_service(&node, run, me)?;
        let listener = own_bell
            .listener_builder()
            .create()
            .map_err(|e| terr("listener", e))?;
        let control_service = pubsub!(
            node,
            service_name(run, &format!("control/{me}"))?,
            Control,
            1
        )
        .map_err(|e| terr("control service", e))?;
        let control = control_service
            .subscriber_builder()
            .create()
            .map_err(|e| terr("control subscriber", e))?;
        let slice_len = opts.expected_markers.max(1).next_power_of_two();
        let markers_service = slice_pubsub!(node, service_name(run, "markers")?, Marker)
            .map_err(|e| terr("markers service", e))?;
        let tractions_service = slice_pubsub!(node, service_name(run, "tractions")?, Traction)
            .map_err(|e| terr("tractions service", e))?;
        let (mut markers_pub, mut markers_sub, mut tractions_pub, mut tractions_sub) =
            (None, None, None, None);
        if opts.role == role::FLUID {
            markers_sub = Some(
                markers_service
                    .subscriber_builder()
                    .create()
                    .map_err(|e| terr("markers subscriber", e))?,
            );
            tractions_pub = Some(
                tractions_service
                    .publisher_builder()
                    .initial_max_slice_len(slice_len)
                    .allocation_strategy(AllocationStrategy::PowerOfTwo)
                    .max_loaned_samples(1)
                    .create()
                    .map_err(|e| terr("tractions publisher", e))?,
            );
        } else {
            tractions_sub = Some(
                tractions_service
                    .subscriber_builder()
                    .create()
                    .map_err(|e| terr("tractions subscriber", e))?,
            );
            markers_pub = Some(
                markers_service
                    .publisher_builder()
                    .initial_max_slice_len(slice_len)
                    .allocation_strategy(AllocationStrategy::PowerOfTwo)
                    .max_loaned_samples(1)
                    .create()
                    .map_err(|e| terr("markers publisher", e))?,
            );
        }
        let status_service = pubsub!(node, service_name(run, "status")?, Status, 2)
            .map_err(|e| terr("status service", e))?;
        let status = status_service
            .publisher_builder()
            .max_loaned_samples(1)
            .create()
            .map_err(|e| terr("status publisher", e))?;
        let (to_launcher, b1) = notifier_to(&node, run, "launcher")?;
        let (to_peer, b2) = notifier_to(&node, run, peer)?;
        // Installs iceoryx2's SIGINT/SIGTERM handler now (it is lazy otherwise).
        signal_check(&node)?;
        Ok(Endpoint {
            ppid: std::os::unix::process::parent_id(),
            opts,
            node,
            listener,
            to_launcher,
            to_peer,
            control,
            status,
            markers_pub,
            markers_sub,
            tractions_pub,
            tractions_sub,
            _bells: vec![Bell { _service: own_bell }, b1, b2],
            next_step: None,
            wait_s: 0.0,
            current: StepInfo {
                step: 0,
                time: 0.0,
                dt: 0.0,
            },
        })
    }

    /// The run.
    pub fn run(&self) -> RunId {
        self.opts.run
    }

    /// Seconds spent waiting for messages since the last call (and resets the count).
    pub fn take_wait_s(&mut self) -> f64 {
        std::mem::take(&mut self.wait_s)
    }

    fn header(&self, kind: u32, s: &StepInfo, count: u64) -> Header {
        Header {
            protocol: self.opts.protocol,
            ..Header::new(kind, self.opts.run.0, s.step, s.time, s.dt, count)
        }
    }

    /// Sleeps on the own bell until a message, a death, or `timeout`; checks signals and the
    /// parent first.
    fn wait_bell(&mut self, timeout: Duration) -> Result<Wake, CouplingError> {
        signal_check(&self.node)?;
        if std::os::unix::process::parent_id() != self.ppid {
            return Err(CouplingError::LauncherGone { ppid: self.ppid });
        }
        let mut dead = false;
        let mut msg = false;
        let t0 = Instant::now();
        self.listener
            .timed_wait(
                |a| {
                    if a.id.as_value() == EVENT_DEAD {
                        dead = true;
                    } else {
                        msg = true;
                    }
                },
                timeout.min(POLL),
            )
            .map_err(wait_err)?;
        self.wait_s += t0.elapsed().as_secs_f64();
        Ok(if dead {
            Wake::Dead
        } else if msg {
            Wake::Message
        } else {
            Wake::Timeout
        })
    }

    fn try_control(&mut self) -> Result<Option<Control>, CouplingError> {
        let Some(sample) = self
            .control
            .receive()
            .map_err(|e| terr("control receive", e))?
        else {
            return Ok(None);
        };
        let c = *sample.payload();
        drop(sample);
        check_header(&c.header, self.opts.run, kind::CONTROL, "a command")?;
        Ok(Some(c))
    }

    /// Waits for the next command of the launcher (with the deadline). A STEP must carry the
    /// next step number; OUTPUT and CHECKPOINT the step about to be taken.
    pub fn next_command(&mut self) -> Result<Control, CouplingError> {
        let t0 = Instant::now();
        loop {
            if let Some(c) = self.try_control()? {
                let expected = self.next_step;
                match c.command {
                    command::STEP => {
                        if let Some(e) = expected
                            && c.header.step != e
                        {
                            return Err(CouplingError::StepMismatch {
                                what: "a STEP command".into(),
                                expected: e,
                                got: c.header.step,
                            });
                        }
                        self.next_step = Some(c.header.step + 1);
                    }
                    command::OUTPUT | command::CHECKPOINT => {
                        if let Some(e) = expected
                            && c.header.step != e
                        {
                            return Err(CouplingError::StepMismatch {
                                what: "an OUTPUT command".into(),
                                expected: e,
                                got: c.header.step,
                            });
                        }
                    }
                    command::STOP => {}
                    other => {
                        return Err(CouplingError::Protocol(format!("unknown command {other}")));
                    }
                }
                self.current = StepInfo {
                    step: c.header.step,
                    time: c.header.time,
                    dt: c.header.dt,
                };
                return Ok(c);
            }
            // The launcher supervises the peer with the same deadline and starts its clock
            // later: waiting longer here lets it name the one that hung, not this one. A dead
            // launcher is noticed anyway (the parent-pid check of every wait).
            let left = self.command_deadline_left(t0)?;
            if let Wake::Dead = self.wait_bell(left)? {
                // The peer may have died on its own (the launcher then sends STOP), or the
                // launcher itself may be the one that died: a STOP within the grace wins.
                if let Some(c) = self.control_within(DEATH_GRACE)? {
                    self.current = StepInfo {
                        step: c.header.step,
                        time: c.header.time,
                        dt: c.header.dt,
                    };
                    return Ok(c);
                }
                return Err(CouplingError::PeerDied {
                    what: "a command of the launcher".into(),
                });
            }
        }
    }

    /// What is left of the wait for a launcher's command: twice the step deadline plus the
    /// launcher's own grace for a stop (10 s).
    fn command_deadline_left(&self, t0: Instant) -> Result<Duration, CouplingError> {
        let limit = 2 * self.opts.deadline + Duration::from_secs(10);
        let e = t0.elapsed();
        if e >= limit {
            return Err(CouplingError::Deadline {
                what: "command of the launcher".into(),
                waited_s: e.as_secs_f64(),
            });
        }
        Ok(limit - e)
    }

    /// What is left of a wait for the peer's data: the step deadline plus a grace of
    /// [`DATA_GRACE`]. The launcher's clock for the step started earlier and ends first, so it
    /// is the launcher that names a frozen peer (this solver's [`report::WAITING`] tells it
    /// whom this one waits for); the grace only matters without a launcher.
    fn deadline_left(&self, t0: Instant, what: &str) -> Result<Duration, CouplingError> {
        let limit = self.opts.deadline + DATA_GRACE;
        let e = t0.elapsed();
        if e >= limit {
            return Err(CouplingError::Deadline {
                what: what.into(),
                waited_s: e.as_secs_f64(),
            });
        }
        Ok(limit - e)
    }

    /// Tells the launcher that this solver waits for `awaited` (once per wait).
    fn send_waiting(&mut self, awaited: &str) -> Result<(), CouplingError> {
        self.send_message(report::WAITING, &format!("waiting for {awaited}"))
    }

    /// A status of `report` whose only content is `message`.
    fn send_message(&mut self, report: u32, message: &str) -> Result<(), CouplingError> {
        let mut s = Status {
            report,
            ..Default::default()
        };
        s.set_message(message);
        self.send_status(s)
    }

    /// A command of the launcher arriving within `grace` (polled), if any.
    fn control_within(&mut self, grace: Duration) -> Result<Option<Control>, CouplingError> {
        let t0 = Instant::now();
        loop {
            if let Some(c) = self.try_control()? {
                return Ok(Some(c));
            }
            if t0.elapsed() >= grace {
                return Ok(None);
            }
            std::thread::sleep(Duration::from_millis(2));
        }
    }

    /// Between data waits: a STOP of the launcher ends the wait.
    fn stop_pending(&mut self, what: &str) -> Result<(), CouplingError> {
        if let Some(c) = self.try_control()? {
            if c.command == command::STOP {
                return Err(CouplingError::Stopped { what: what.into() });
            }
            return Err(CouplingError::Protocol(format!(
                "command {} arrived while waiting for {what}",
                c.command
            )));
        }
        Ok(())
    }

    fn send_status(&mut self, mut s: Status) -> Result<(), CouplingError> {
        s.header = Header {
            protocol: self.opts.protocol,
            ..Header::new(
                kind::STATUS,
                self.opts.run.0,
                self.current.step,
                self.current.time,
                self.current.dt,
                0,
            )
        };
        s.role = self.opts.role;
        self.status
            .send_copy(s)
            .map_err(|e| terr("status send", e))?;
        self.to_launcher
            .notify()
            .map_err(|e| terr("notify launcher", e))?;
        Ok(())
    }

    /// The start-up handshake: tells the launcher this solver is set up and connected.
    /// `s` carries the first `dt_limit` and the marker count.
    pub fn send_ready(&mut self, s: Status) -> Result<(), CouplingError> {
        self.send_status(Status {
            report: report::READY,
            answers: 0,
            ..s
        })
    }

    /// Answers the command `answers` (a [`command`]) of the current step.
    pub fn send_done(&mut self, answers: u32, s: Status) -> Result<(), CouplingError> {
        self.send_status(Status {
            report: report::DONE,
            answers,
            ..s
        })
    }

    /// Reports a failure (then the solver should exit non-zero).
    pub fn send_failed(&mut self, message: &str) -> Result<(), CouplingError> {
        self.send_message(report::FAILED, message)
    }

    fn wrong(&self, call: &'static str) -> CouplingError {
        CouplingError::WrongRole {
            role: role_name(self.opts.role),
            call,
        }
    }
}

/// Picks an endpoint's subscriber of one payload type.
type SubscriberOf<T> = fn(&Endpoint) -> Option<&Subscriber<Ipc, [T], Header>>;

/// The names one direction of the data exchange goes by in messages.
struct Flow {
    /// The payload, plural: "markers" or "tractions".
    name: &'static str,
    /// The header kind.
    kind: u32,
    /// The kind of a repeat of the last records, where the flow has one.
    again: Option<u32>,
    /// Who receives it: "fluid" / "solid".
    receiver: &'static str,
    /// The calls, for wrong-role errors.
    send_call: &'static str,
    recv_call: &'static str,
    /// "the markers", and what a receiver waits for: "markers from the solid".
    the: &'static str,
    awaited: &'static str,
}

const MARKERS: Flow = Flow {
    name: "markers",
    kind: kind::MARKERS,
    again: Some(kind::MARKERS_AGAIN),
    receiver: "fluid",
    send_call: "send markers",
    recv_call: "receive markers",
    the: "the markers",
    awaited: "markers from the solid",
};

const TRACTIONS: Flow = Flow {
    name: "tractions",
    kind: kind::TRACTIONS,
    again: None,
    receiver: "solid",
    send_call: "send tractions",
    recv_call: "receive tractions",
    the: "the tractions",
    awaited: "tractions from the fluid",
};

impl Endpoint {
    /// Publishes one step's records behind a header and rings the peer's bell.
    fn publish<T: fmt::Debug + Copy + ZeroCopySend + 'static>(
        &self,
        flow: &Flow,
        publisher: Option<&Publisher<Ipc, [T], Header>>,
        s: &StepInfo,
        records: &[T],
    ) -> Result<(), CouplingError> {
        self.publish_as(flow, flow.kind, records.len(), publisher, s, records)
    }

    /// Publishes `records` behind a header of `kind` and `count` (a repeat: no records, the
    /// count repeated).
    fn publish_as<T: fmt::Debug + Copy + ZeroCopySend + 'static>(
        &self,
        flow: &Flow,
        kind: u32,
        count: usize,
        publisher: Option<&Publisher<Ipc, [T], Header>>,
        s: &StepInfo,
        records: &[T],
    ) -> Result<(), CouplingError> {
        let h = self.header(kind, s, count as u64);
        let p = publisher.ok_or_else(|| self.wrong(flow.send_call))?;
        let mut sample = p
            .loan_slice_uninit(records.len())
            .map_err(|e| terr(&format!("{} loan", flow.name), e))?;
        *sample.user_header_mut() = h;
        let sample = sample.write_from_slice(records);
        let reached = sample
            .send()
            .map_err(|e| terr(&format!("{} send", flow.name), e))?;
        if reached == 0 {
            return Err(CouplingError::Transport(format!(
                "{} reached no subscriber: the {} is not connected",
                flow.name, flow.receiver
            )));
        }
        self.to_peer
            .notify()
            .map_err(|e| terr(&format!("notify {}", flow.receiver), e))?;
        Ok(())
    }

    /// Waits (no spinning) for step `s`'s records, checks their header and copies them to `out`
    /// (a repeat of the last records, where the flow has one, leaves `out` as it is).
    fn receive<T: fmt::Debug + Copy + ZeroCopySend + 'static>(
        &mut self,
        flow: &Flow,
        subscriber: SubscriberOf<T>,
        s: &StepInfo,
        out: &mut Vec<T>,
    ) -> Result<MarkersIn, CouplingError> {
        if subscriber(self).is_none() {
            return Err(self.wrong(flow.recv_call));
        }
        let t0 = Instant::now();
        let announce_after = self.opts.deadline / 4;
        let mut announced = false;
        loop {
            let sub = subscriber(self).expect("checked");
            if let Some(sample) = sub
                .receive()
                .map_err(|e| terr(&format!("{} receive", flow.name), e))?
            {
                let h = *sample.user_header();
                let again = flow.again.is_some_and(|k| k == h.kind);
                let expect = if again { h.kind } else { flow.kind };
                check_header(&h, self.opts.run, expect, flow.name)?;
                if h.step != s.step || h.iteration != 0 {
                    return Err(CouplingError::StepMismatch {
                        what: flow.name.into(),
                        expected: s.step,
                        got: h.step,
                    });
                }
                let payload = sample.payload();
                if again {
                    if !payload.is_empty() {
                        return Err(CouplingError::Protocol(format!(
                            "{} again of step {}: {} records where none were expected",
                            flow.name,
                            h.step,
                            payload.len()
                        )));
                    }
                    check_again(flow.name, h.count as usize, out.len())?;
                    return Ok(MarkersIn::Again);
                }
                if payload.len() as u64 != h.count {
                    return Err(CouplingError::Protocol(format!(
                        "{} of step {}: header count {} but {} records",
                        flow.name,
                        h.step,
                        h.count,
                        payload.len()
                    )));
                }
                out.clear();
                out.extend_from_slice(payload);
                return Ok(MarkersIn::New);
            }
            self.stop_pending(flow.the)?;
            let mut left = self.deadline_left(t0, flow.awaited)?;
            if !announced {
                let e = t0.elapsed();
                if e >= announce_after {
                    self.send_waiting(flow.awaited)?;
                    announced = true;
                } else {
                    left = left.min(announce_after - e);
                }
            }
            if let Wake::Dead = self.wait_bell(left)? {
                // At the end of a run the peer may exit on its STOP a moment before this
                // solver's STOP arrives: a STOP within the grace is a clean stop.
                if let Some(c) = self.control_within(DEATH_GRACE)? {
                    if c.command == command::STOP {
                        return Err(CouplingError::Stopped {
                            what: flow.the.into(),
                        });
                    }
                    return Err(CouplingError::Protocol(format!(
                        "command {} arrived while waiting for {}",
                        c.command, flow.the
                    )));
                }
                return Err(CouplingError::PeerDied {
                    what: flow.the.into(),
                });
            }
        }
    }
}

impl Endpoint {
    /// The result of sending the `what`: a transport failure is looked at again
    /// ([`Endpoint::send_failed_or_stopped`]).
    fn sent(&mut self, what: &str, r: Result<(), CouplingError>) -> Result<(), CouplingError> {
        match r {
            Err(e @ CouplingError::Transport(_)) => self.send_failed_or_stopped(what, e),
            other => other,
        }
    }

    /// A failed send: when the peer left on the launcher's STOP (a stop in the middle of a
    /// step), this solver's STOP follows within the grace and the stop is a clean one.
    fn send_failed_or_stopped(
        &mut self,
        what: &str,
        e: CouplingError,
    ) -> Result<(), CouplingError> {
        if let Some(c) = self.control_within(DEATH_GRACE)?
            && c.command == command::STOP
        {
            return Err(CouplingError::Stopped {
                what: format!("sending the {what}"),
            });
        }
        Err(e)
    }
}

impl Coupling for Endpoint {
    fn send_markers(&mut self, s: &StepInfo, markers: &[Marker]) -> Result<(), CouplingError> {
        let sent = self.publish(&MARKERS, self.markers_pub.as_ref(), s, markers);
        self.sent("markers", sent)
    }

    fn send_markers_again(&mut self, s: &StepInfo, count: usize) -> Result<(), CouplingError> {
        let p = self.markers_pub.as_ref();
        let sent = self.publish_as(&MARKERS, kind::MARKERS_AGAIN, count, p, s, &[]);
        self.sent("markers", sent)
    }

    fn recv_markers(
        &mut self,
        s: &StepInfo,
        out: &mut Vec<Marker>,
    ) -> Result<MarkersIn, CouplingError> {
        self.receive(&MARKERS, |e| e.markers_sub.as_ref(), s, out)
    }

    fn send_tractions(&mut self, s: &StepInfo, t: &[Traction]) -> Result<(), CouplingError> {
        let sent = self.publish(&TRACTIONS, self.tractions_pub.as_ref(), s, t);
        self.sent("tractions", sent)
    }

    fn recv_tractions(
        &mut self,
        s: &StepInfo,
        out: &mut Vec<Traction>,
    ) -> Result<(), CouplingError> {
        self.receive(&TRACTIONS, |e| e.tractions_sub.as_ref(), s, out)
            .map(|_| ())
    }
}

type SliceService<T> =
    iceoryx2::service::port_factory::publish_subscribe::PortFactory<Ipc, [T], Header>;

/// The launcher's end: a control publisher per solver, the status subscriber, its bell.
pub struct Supervisor {
    run: RunId,
    node: Node<Ipc>,
    listener: Listener<Ipc>,
    status: Subscriber<Ipc, Status, ()>,
    control_fluid: Publisher<Ipc, Control, ()>,
    control_solid: Publisher<Ipc, Control, ()>,
    bell_fluid: Notifier<Ipc>,
    bell_solid: Notifier<Ipc>,
    _bells: Vec<Bell>,
    _keep: (SliceService<Marker>, SliceService<Traction>),
}

impl Supervisor {
    /// Creates every service of the run and the launcher's ports (before any solver starts).
    pub fn create(run: RunId) -> Result<Supervisor, CouplingError> {
        // The owner file first, so that a launcher killed at any point after leaves files a
        // later launcher can tell are stale.
        std::fs::create_dir_all(IOX_ROOT).map_err(|e| terr("iceoryx2 root", e))?;
        std::fs::write(owner_file(run), std::process::id().to_string())
            .map_err(|e| terr("owner file", e))?;
        let config = iox_config(run)?;
        let node = NodeBuilder::new()
            .name(&NodeName::new("launcher").map_err(|e| terr("node name", e))?)
            .config(&config)
            .create::<Ipc>()
            .map_err(|e| terr("node", e))?;
        let own = bell_service(&node, run, "launcher")?;
        let listener = own
            .listener_builder()
            .create()
            .map_err(|e| terr("listener", e))?;
        let status = pubsub!(node, service_name(run, "status")?, Status, 2)
            .map_err(|e| terr("status service", e))?
            .subscriber_builder()
            .create()
            .map_err(|e| terr("status subscriber", e))?;
        let control_fluid = pubsub!(node, service_name(run, "control/fluid")?, Control, 1)
            .map_err(|e| terr("control service", e))?
            .publisher_builder()
            .max_loaned_samples(1)
            .create()
            .map_err(|e| terr("control publisher", e))?;
        let control_solid = pubsub!(node, service_name(run, "control/solid")?, Control, 1)
            .map_err(|e| terr("control service", e))?
            .publisher_builder()
            .max_loaned_samples(1)
            .create()
            .map_err(|e| terr("control publisher", e))?;
        let markers = slice_pubsub!(node, service_name(run, "markers")?, Marker)
            .map_err(|e| terr("markers service", e))?;
        let tractions = slice_pubsub!(node, service_name(run, "tractions")?, Traction)
            .map_err(|e| terr("tractions service", e))?;
        let (bell_fluid, b1) = notifier_to(&node, run, "fluid")?;
        let (bell_solid, b2) = notifier_to(&node, run, "solid")?;
        signal_check(&node)?;
        Ok(Supervisor {
            run,
            node,
            listener,
            status,
            control_fluid,
            control_solid,
            bell_fluid,
            bell_solid,
            _bells: vec![Bell { _service: own }, b1, b2],
            _keep: (markers, tractions),
        })
    }

    /// The run.
    pub fn run(&self) -> RunId {
        self.run
    }

    /// Sends a command to one solver ([`role::FLUID`] or [`role::SOLID`]) and rings its bell.
    /// Returns false when the solver's control port is not connected.
    pub fn send(
        &self,
        to: u32,
        cmd: u32,
        flags: u32,
        s: &StepInfo,
        output_index: u64,
    ) -> Result<bool, CouplingError> {
        let c = Control {
            header: Header::new(kind::CONTROL, self.run.0, s.step, s.time, s.dt, 0),
            command: cmd,
            flags,
            output_index,
        };
        let (p, n) = if to == role::FLUID {
            (&self.control_fluid, &self.bell_fluid)
        } else {
            (&self.control_solid, &self.bell_solid)
        };
        let reached = p.send_copy(c).map_err(|e| terr("control send", e))?;
        n.notify().map_err(|e| terr("notify solver", e))?;
        Ok(reached > 0)
    }

    /// Waits at most `timeout` for a status; returns at once if one is queued. A status of
    /// another protocol version is returned as is (the caller refuses it by name); one of
    /// another run is an error.
    pub fn wait_status(&self, timeout: Duration) -> Result<Option<Status>, CouplingError> {
        signal_check(&self.node)?;
        if let Some(s) = self.poll_status()? {
            return Ok(Some(s));
        }
        self.listener
            .timed_wait(|_| {}, timeout)
            .map_err(wait_err)?;
        signal_check(&self.node)?;
        self.poll_status()
    }

    /// A queued status, without waiting and without checking for signals: for the launcher
    /// finishing a step after Ctrl-C (when [`Supervisor::wait_status`] would report the
    /// signal at once).
    pub fn poll_status(&self) -> Result<Option<Status>, CouplingError> {
        match self
            .status
            .receive()
            .map_err(|e| terr("status receive", e))?
        {
            Some(s) => self.checked(*s.payload()).map(Some),
            None => Ok(None),
        }
    }

    fn checked(&self, s: Status) -> Result<Status, CouplingError> {
        if s.header.protocol == PROTOCOL_VERSION {
            check_header(&s.header, self.run, kind::STATUS, "a status")?;
        }
        Ok(s)
    }

    /// Cleans up the resources of dead processes of this run, which wakes every survivor
    /// waiting on a bell (with [`EVENT_DEAD`]). Call after `waitpid` reaped a child.
    pub fn cleanup_dead(&self) -> u64 {
        self.node.try_cleanup_dead_nodes().cleanups
    }

    /// True when SIGINT or SIGTERM reached the launcher.
    pub fn interrupted(&self) -> Option<&'static str> {
        match signal_check(&self.node) {
            Err(CouplingError::Interrupted(s)) => Some(s),
            _ => None,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn run_ids_round_trip_and_differ() {
        let a = RunId::new_unique();
        let b = RunId::new_unique();
        assert_ne!(a, b);
        assert_eq!(RunId::parse(&a.to_string()).unwrap(), a);
        assert!(RunId::parse("xyz").unwrap_err().contains("16 hexadecimal"));
        assert_eq!(RunId(0xab).service_prefix(), "fsi/00000000000000ab");
    }

    #[test]
    fn a_run_is_stale_only_once_its_launcher_and_solvers_are_gone() {
        let mut done = std::process::Command::new("true").spawn().unwrap();
        let _ = done.wait();
        let dead = done.id();
        std::fs::create_dir_all(IOX_ROOT).unwrap();
        let run = RunId::new_unique();
        // A dead launcher whose solver (this process) still runs: kept.
        std::fs::write(owner_file(run), dead.to_string()).unwrap();
        record_child(run, std::process::id()).unwrap();
        assert!(!remove_stale_runs().iter().any(|(r, _)| *r == run));
        assert!(owner_file(run).exists());
        // All of them gone: removed, named by the launcher's pid.
        std::fs::write(owner_file(run), format!("{dead} {dead}")).unwrap();
        let removed = remove_stale_runs();
        assert!(removed.contains(&(run, dead as i32)), "{removed:?}");
        assert!(!owner_file(run).exists());
    }

    /// Markers again (kind 5) over iceoryx2 itself, two endpoints of one run in two threads:
    /// the receiver keeps its copy, a repeat of another count than the receiver holds is
    /// refused by name, a repeat of another step too, and new markers after a repeat are copied
    /// again (the in-process edge's test, `coupling::tests`, over the shared memory).
    #[test]
    fn markers_again_cross_iceoryx2_and_a_wrong_count_is_refused() {
        std::fs::create_dir_all(IOX_ROOT).unwrap();
        let run = RunId::new_unique();
        // Owned by this process, so that no launcher beside it takes the run for stale.
        std::fs::write(owner_file(run), std::process::id().to_string()).unwrap();
        let opts = move |role| EndpointOptions {
            run,
            role,
            deadline: Duration::from_secs(20),
            expected_markers: 4,
            protocol: PROTOCOL_VERSION,
        };
        let step = |n: u64| StepInfo {
            step: n,
            time: n as f64,
            dt: 1.0,
        };
        let m: Vec<Marker> = (0..3)
            .map(|i| Marker {
                id: 10 + i,
                ..Default::default()
            })
            .collect();
        // The fluid's end first (its subscriber exists before the solid sends); the solid
        // sends one step, then waits for the fluid's word that it was received. A panic on
        // either side drops its channel end and ends the other's wait: no hang.
        let mut f = Endpoint::connect(opts(role::FLUID)).unwrap();
        let (received, next) = std::sync::mpsc::channel::<()>();
        let solid = {
            let m = m.clone();
            std::thread::spawn(move || {
                let mut s = Endpoint::connect(opts(role::SOLID)).unwrap();
                let wait = || next.recv_timeout(Duration::from_secs(20)).is_ok();
                s.send_markers(&step(0), &m).unwrap();
                assert!(wait());
                s.send_markers_again(&step(1), 3).unwrap();
                assert!(wait());
                // The sender keeps no count: the receiver refuses.
                s.send_markers_again(&step(2), 4).unwrap();
                assert!(wait());
                s.send_markers_again(&step(4), 3).unwrap();
                assert!(wait());
                s.send_markers(&step(5), &m[..2]).unwrap();
                assert!(wait());
            })
        };
        let mut out = Vec::new();
        assert_eq!(f.recv_markers(&step(0), &mut out).unwrap(), MarkersIn::New);
        assert_eq!(out, m);
        received.send(()).unwrap();
        out[1].id = 99;
        assert_eq!(
            f.recv_markers(&step(1), &mut out).unwrap(),
            MarkersIn::Again
        );
        assert_eq!(out.iter().map(|m| m.id).collect::<Vec<_>>(), [10, 99, 12]);
        received.send(()).unwrap();
        let err = f.recv_markers(&step(2), &mut out).unwrap_err();
        assert_eq!(
            err.to_string(),
            "protocol mismatch: markers again: 4 of them, but the last markers were 3"
        );
        received.send(()).unwrap();
        assert!(matches!(
            f.recv_markers(&step(3), &mut out),
            Err(CouplingError::StepMismatch {
                expected: 3,
                got: 4,
                ..
            })
        ));
        received.send(()).unwrap();
        assert_eq!(f.recv_markers(&step(5), &mut out).unwrap(), MarkersIn::New);
        assert_eq!(out, m[..2]);
        received.send(()).unwrap();
        solid.join().unwrap();
        drop(f);
        remove_run_files(run);
    }

    #[test]
    fn shm_estimate_is_checked_against_free_space() {
        assert!(check_shm(1).is_ok());
        let err = check_shm(u64::MAX).unwrap_err();
        assert!(err.contains("/dev/shm has"), "{err}");
    }
}
