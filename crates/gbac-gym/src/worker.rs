//! One Python worker process (the Python half is `python/gbac_worker.py`); the bytes it
//! exchanges are [`crate::wire`]'s. Every read has a deadline; a worker that raised, died or stopped
//! answering becomes an [`EnvError::Backend`] with its label and last stderr lines.

use std::collections::VecDeque;
use std::io::{BufRead, BufReader, ErrorKind, Read, Write};
use std::process::{Child, ChildStdin, ChildStdout, Command, Stdio};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use gbac_envs::{Action, EnvError};
use serde::Deserialize;

use crate::python::{Python, last_lines};
use crate::wire::{
    GameSpec, OP_CLOSE, OP_HELLO, OP_LOAD, OP_MAKE, OP_RESET, OP_SAVE, OP_STEP, PROTOCOL,
    RESET_RECORD, STATUS_OK, STEP_RECORD, SlotShape, StepRecord, copy_frame, encode_steps,
};

/// Pipe buffers asked of the kernel: a few full-frame RGB replies fit without a wake-up.
const PIPE_SIZE: usize = 1 << 20;
/// Stderr lines kept for error reports.
const STDERR_LINES: usize = 40;
/// Starting Python and importing the emulators can take a while on a cold machine.
pub(crate) const STARTUP_TIMEOUT: Duration = Duration::from_secs(120);

/// An action as sent, to check that the env above consumes the step that was run for it.
#[derive(Debug, Clone, PartialEq)]
pub(crate) enum SentAction {
    Discrete(usize),
    Continuous(Vec<u32>),
}

impl SentAction {
    pub fn of(action: Action<'_>) -> Self {
        match action {
            Action::Discrete(a) => Self::Discrete(a),
            Action::Continuous(a) => Self::Continuous(a.iter().map(|v| v.to_bits()).collect()),
        }
    }

    pub fn matches(&self, action: Action<'_>) -> bool {
        match (self, action) {
            (Self::Discrete(a), Action::Discrete(b)) => *a == b,
            (Self::Continuous(a), Action::Continuous(b)) => {
                a.len() == b.len() && a.iter().zip(b).all(|(x, y)| *x == y.to_bits())
            }
            _ => false,
        }
    }
}

/// A step run ahead for a slot (by a batched step), waiting for its env to take it.
#[derive(Debug)]
pub(crate) struct Pending {
    pub action: SentAction,
    pub record: StepRecord,
    pub frame: Vec<u8>,
}

/// A running worker process.
pub(crate) struct Worker {
    child: Child,
    stdin: ChildStdin,
    stdout: ChildStdout,
    stderr: Arc<Mutex<VecDeque<String>>>,
    label: String,
    timeout: Duration,
    request: Vec<u8>,
    reply: Vec<u8>,
    /// Why the worker cannot be used any more, once it failed.
    broken: Option<String>,
    /// Per slot: its frame shape and a step run ahead for it.
    pub slots: Vec<SlotShape>,
    pub pending: Vec<Option<Pending>>,
    spare_frames: Vec<Vec<u8>>,
    pid: u32,
    /// The batch index of this worker's slot 0, for messages.
    first_env: usize,
}

impl std::fmt::Debug for Worker {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Worker")
            .field("label", &self.label)
            .field("pid", &self.pid)
            .field("slots", &self.slots.len())
            .finish_non_exhaustive()
    }
}

#[derive(Debug, Deserialize)]
struct Hello {
    protocol: u32,
}

/// Why a read failed, before it becomes an error message.
enum ReadFail {
    Eof,
    Timeout,
    Io(std::io::Error),
}

impl Worker {
    /// Starts `python` on the worker script (without waiting for it: see [`Worker::hello`]).
    ///
    /// The worker runs in a process group of its own: a terminal's Ctrl-C (SIGINT to the
    /// whole foreground group), `timeout -s INT` and `kill -INT -<pgid>` reach the trainer
    /// alone, which stops after its update, saves the games through the still-running
    /// workers, and then closes them. A worker whose trainer is gone reads the end of its
    /// stdin and exits.
    pub fn spawn(
        python: &Python,
        label: String,
        first_env: usize,
        timeout: Duration,
    ) -> Result<Self, EnvError> {
        let script = Python::worker_script()?;
        let mut command = Command::new(python.executable());
        #[cfg(unix)]
        std::os::unix::process::CommandExt::process_group(&mut command, 0);
        let mut child = command
            .arg(&script)
            .env("PYGAME_HIDE_SUPPORT_PROMPT", "1")
            .env("SDL_VIDEODRIVER", "dummy")
            .env("SDL_AUDIODRIVER", "dummy")
            .env("PYTHONUNBUFFERED", "1")
            .stdin(Stdio::piped())
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .map_err(|e| {
                EnvError::Backend(format!(
                    "cannot start Python {} for {label}: {e}",
                    python.executable().display()
                ))
            })?;
        let stdin = child.stdin.take().expect("piped stdin");
        let stdout = child.stdout.take().expect("piped stdout");
        let stderr = child.stderr.take().expect("piped stderr");
        #[cfg(target_os = "linux")]
        {
            // Best effort: the default 64 KiB pipe splits every full frame in two.
            let _ = rustix::pipe::fcntl_setpipe_size(&stdin, PIPE_SIZE);
            let _ = rustix::pipe::fcntl_setpipe_size(&stdout, PIPE_SIZE);
        }
        rustix::io::ioctl_fionbio(&stdout, true)
            .map_err(|e| EnvError::Backend(format!("cannot set up {label}'s pipe: {e}")))?;
        let tail = Arc::new(Mutex::new(VecDeque::with_capacity(STDERR_LINES)));
        let echo = std::env::var_os("GBAC_GYM_VERBOSE").is_some_and(|v| v != "0");
        let sink = Arc::clone(&tail);
        let name = label.clone();
        std::thread::Builder::new()
            .name(format!("gbac-gym stderr {label}"))
            .spawn(move || {
                for line in BufReader::new(stderr).lines().map_while(Result::ok) {
                    if echo {
                        eprintln!("[{name}] {line}");
                    }
                    let mut tail = sink.lock().unwrap_or_else(|p| p.into_inner());
                    if tail.len() == STDERR_LINES {
                        tail.pop_front();
                    }
                    tail.push_back(line);
                }
            })
            .map_err(|e| EnvError::Backend(format!("cannot start a thread for {label}: {e}")))?;
        let pid = child.id();
        Ok(Self {
            child,
            stdin,
            stdout,
            stderr: tail,
            label,
            timeout,
            request: Vec::new(),
            reply: Vec::new(),
            broken: None,
            slots: Vec::new(),
            pending: Vec::new(),
            spare_frames: Vec::new(),
            pid,
            first_env,
        })
    }

    /// The worker's process id.
    pub fn pid(&self) -> u32 {
        self.pid
    }

    /// Sends the greeting (pipelined: read the answer with [`Worker::hello_reply`]).
    pub fn hello(&mut self) -> Result<(), EnvError> {
        self.send(OP_HELLO, |_| {})
    }

    /// Reads the greeting's answer and checks the protocol version.
    pub fn hello_reply(&mut self) -> Result<(), EnvError> {
        self.recv(STARTUP_TIMEOUT)?;
        let hello: Hello = serde_json::from_slice(&self.reply)
            .map_err(|e| self.fail(format!("answered the greeting with something else ({e})")))?;
        if hello.protocol != PROTOCOL {
            return Err(self.fail(format!(
                "speaks protocol {}, this gbac-gym {PROTOCOL}: its script is stale",
                hello.protocol
            )));
        }
        Ok(())
    }

    /// Sends a request to make a game (pipelined: read it with [`Worker::make_reply`]).
    pub fn make(&mut self, config: &serde_json::Value) -> Result<(), EnvError> {
        let json = config.to_string();
        self.send(OP_MAKE, |buf| buf.extend_from_slice(json.as_bytes()))
    }

    /// Reads a made game's spec and registers its slot.
    pub fn make_reply(&mut self) -> Result<GameSpec, EnvError> {
        self.recv(STARTUP_TIMEOUT)?;
        let spec: GameSpec = serde_json::from_slice(&self.reply)
            .map_err(|e| self.fail(format!("described its game unreadably ({e})")))?;
        let shape = SlotShape {
            spec: spec.observation_spec()?,
            layout: spec.layout,
        };
        if spec.slot as usize != self.slots.len() {
            return Err(self.fail(format!("numbered its game {}", spec.slot)));
        }
        self.slots.push(shape);
        self.pending.push(None);
        Ok(spec)
    }

    /// Resets one slot now, writing its first frame into `frame`; returns its lives.
    pub fn reset_now(
        &mut self,
        slot: u32,
        seed: Option<u64>,
        frame: &mut [u8],
    ) -> Result<Option<u32>, EnvError> {
        self.pending[slot as usize] = None;
        self.send(OP_RESET, |buf| {
            buf.extend_from_slice(&1u32.to_le_bytes());
            buf.extend_from_slice(&slot.to_le_bytes());
            buf.push(u8::from(seed.is_some()));
            buf.extend_from_slice(&seed.unwrap_or(0).to_le_bytes());
        })?;
        let timeout = self.timeout;
        self.recv(timeout)
            .map_err(|e| self.while_doing(e, "resetting", slot))?;
        let shape = self.slots[slot as usize];
        let need = RESET_RECORD + shape.spec.len();
        if self.reply.len() != need {
            return Err(self.fail(format!(
                "sent a reset of {} bytes, {need} expected",
                self.reply.len()
            )));
        }
        let lives = i32::from_le_bytes(self.reply[..4].try_into().expect("4 bytes"));
        copy_frame(shape, &self.reply[RESET_RECORD..], frame);
        Ok(u32::try_from(lives).ok())
    }

    /// Sends one step for each `(slot, action)` (pipelined: read with [`Worker::step_reply`]).
    pub fn send_steps(&mut self, items: &[(u32, Action<'_>)]) -> Result<(), EnvError> {
        let sent = self.send(OP_STEP, |buf| encode_steps(buf, items));
        // A worker that died before the request was written fails here, not in the reply:
        // the error names the env it was about to step either way.
        sent.map_err(|e| match items.first() {
            Some(&(slot, _)) => self.while_doing(e, "stepping", slot),
            None => e,
        })
    }

    /// Reads the replies to [`Worker::send_steps`] (one per slot, in order), keeping each
    /// slot's result as pending. A game that raised does not stop the others' replies from
    /// being read; the first error is returned after all of them.
    pub fn recv_steps(&mut self, items: &[(u32, Action<'_>)]) -> Result<(), EnvError> {
        let timeout = self.timeout;
        let mut first_error = None;
        for &(slot, action) in items {
            if let Err(e) = self.recv(timeout) {
                if self.broken.is_some() {
                    return Err(self.while_doing(e, "stepping", slot));
                }
                first_error.get_or_insert(e);
                continue;
            }
            let record = self.parse_step(slot)?;
            let shape = self.slots[slot as usize];
            let mut frame = self
                .spare_frames
                .pop()
                .filter(|f| f.len() == shape.spec.len())
                .unwrap_or_else(|| vec![0; shape.spec.len()]);
            copy_frame(shape, &self.reply[STEP_RECORD..], &mut frame);
            self.pending[slot as usize] = Some(Pending {
                action: SentAction::of(action),
                record,
                frame,
            });
        }
        first_error.map_or(Ok(()), Err)
    }

    /// Steps one slot now, writing its frame into `frame`.
    pub fn step_now(
        &mut self,
        slot: u32,
        action: Action<'_>,
        frame: &mut [u8],
    ) -> Result<StepRecord, EnvError> {
        self.pending[slot as usize] = None;
        self.send_steps(&[(slot, action)])?;
        let timeout = self.timeout;
        self.recv(timeout)
            .map_err(|e| self.while_doing(e, "stepping", slot))?;
        let record = self.parse_step(slot)?;
        copy_frame(self.slots[slot as usize], &self.reply[STEP_RECORD..], frame);
        Ok(record)
    }

    /// The Python side of a game's state, as opaque bytes.
    pub fn save(&mut self, slot: u32) -> Result<Vec<u8>, EnvError> {
        self.send(OP_SAVE, |buf| buf.extend_from_slice(&slot.to_le_bytes()))?;
        let timeout = self.timeout;
        self.recv(timeout)?;
        Ok(self.reply.clone())
    }

    /// Restores a state taken by [`Worker::save`] into `slot`.
    pub fn load(&mut self, slot: u32, state: &[u8]) -> Result<(), EnvError> {
        self.pending[slot as usize] = None;
        self.send(OP_LOAD, |buf| {
            buf.extend_from_slice(&slot.to_le_bytes());
            buf.extend_from_slice(state);
        })?;
        let timeout = self.timeout;
        self.recv(timeout)
    }

    /// `e` with the env the worker was busy with when it failed.
    fn while_doing(&self, e: EnvError, what: &str, slot: u32) -> EnvError {
        match e {
            EnvError::Backend(msg) => EnvError::Backend(format!(
                "while {what} env {}: {msg}",
                self.first_env + slot as usize
            )),
            other => other,
        }
    }

    /// Takes the step run ahead for `slot`, if any.
    pub fn take_pending(&mut self, slot: u32) -> Option<Pending> {
        self.pending[slot as usize].take()
    }

    /// Gives a frame buffer back for later pending steps.
    pub fn recycle(&mut self, frame: Vec<u8>) {
        if self.spare_frames.len() < self.slots.len() {
            self.spare_frames.push(frame);
        }
    }

    /// Forgets every step run ahead (after an error, the batch is reset).
    pub fn clear_pending(&mut self) {
        for p in &mut self.pending {
            *p = None;
        }
    }

    /// The record of the step reply in `self.reply`, checked to hold `slot`'s frame.
    fn parse_step(&mut self, slot: u32) -> Result<StepRecord, EnvError> {
        let need = STEP_RECORD + self.slots[slot as usize].spec.len();
        if self.reply.len() != need {
            return Err(self.fail(format!(
                "sent a step of {} bytes, {need} expected",
                self.reply.len()
            )));
        }
        Ok(StepRecord::decode(&self.reply[..STEP_RECORD]))
    }

    /// Writes one request.
    fn send(&mut self, op: u8, body: impl FnOnce(&mut Vec<u8>)) -> Result<(), EnvError> {
        if let Some(why) = &self.broken {
            return Err(EnvError::Backend(why.clone()));
        }
        self.request.clear();
        self.request.extend_from_slice(&[0; 4]);
        self.request.push(op);
        body(&mut self.request);
        let len = (self.request.len() - 4) as u32;
        self.request[..4].copy_from_slice(&len.to_le_bytes());
        if let Err(e) = self.stdin.write_all(&self.request) {
            return Err(self.died(&format!("could not be written to ({e})")));
        }
        Ok(())
    }

    /// Reads one reply into `self.reply`; an error status becomes the worker's message.
    fn recv(&mut self, timeout: Duration) -> Result<(), EnvError> {
        if let Some(why) = &self.broken {
            return Err(EnvError::Backend(why.clone()));
        }
        let deadline = Instant::now() + timeout;
        let mut header = [0u8; 5];
        self.read_exact_until(&mut header, deadline, timeout)?;
        let len = u32::from_le_bytes(header[..4].try_into().expect("4 bytes")) as usize;
        let mut reply = std::mem::take(&mut self.reply);
        reply.resize(len.saturating_sub(1), 0);
        let read = self.read_exact_until(&mut reply, deadline, timeout);
        self.reply = reply;
        read?;
        if header[4] != STATUS_OK {
            // The worker survives its exceptions: only this request failed.
            return Err(EnvError::Backend(format!(
                "{} raised in Python:\n{}",
                self.label,
                String::from_utf8_lossy(&self.reply).trim_end()
            )));
        }
        Ok(())
    }

    fn read_exact_until(
        &mut self,
        buf: &mut [u8],
        deadline: Instant,
        timeout: Duration,
    ) -> Result<(), EnvError> {
        match read_exact(&mut self.stdout, buf, deadline) {
            Ok(()) => Ok(()),
            Err(ReadFail::Eof) => Err(self.died("closed its pipe")),
            Err(ReadFail::Io(e)) => Err(self.died(&format!("could not be read ({e})"))),
            Err(ReadFail::Timeout) => {
                let why = format!(
                    "{} sent no reply within {:.1} s (stuck, or far slower than expected); \
                     if it is only slow, raise the reply timeout (`--env-timeout SECONDS` in the examples, \
                     `GymConfig::with_timeout`).{}",
                    self.label,
                    timeout.as_secs_f64(),
                    self.stderr_report()
                );
                self.broken = Some(why.clone());
                Err(EnvError::Backend(why))
            }
        }
    }

    /// Marks the worker broken, with its exit status if it has one and its last stderr.
    fn died(&mut self, what: &str) -> EnvError {
        // Give the process a moment to finish dying so its status and last words are in.
        let mut status = None;
        for _ in 0..50 {
            if let Ok(Some(s)) = self.child.try_wait() {
                status = Some(s);
                break;
            }
            std::thread::sleep(Duration::from_millis(10));
        }
        std::thread::sleep(Duration::from_millis(20));
        let status = status.map_or_else(|| "still running".to_owned(), |s| s.to_string());
        let why = format!(
            "{} (pid {}) died: it {what}; process status: {status}.{}",
            self.label,
            self.pid,
            self.stderr_report()
        );
        self.broken = Some(why.clone());
        EnvError::Backend(why)
    }

    fn fail(&mut self, what: String) -> EnvError {
        let why = format!("{} {what}", self.label);
        self.broken = Some(why.clone());
        EnvError::Backend(why)
    }

    fn stderr_report(&self) -> String {
        let tail = self.stderr.lock().unwrap_or_else(|p| p.into_inner());
        if tail.is_empty() {
            " It wrote nothing to stderr.".into()
        } else {
            let text = tail.iter().cloned().collect::<Vec<_>>().join("\n");
            format!(" Its last stderr lines:\n{}", last_lines(&text, 15))
        }
    }
}

impl Drop for Worker {
    fn drop(&mut self) {
        if self.broken.is_none() {
            let _ = self.send(OP_CLOSE, |_| {});
        }
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

/// Reads exactly `buf.len()` bytes from a non-blocking pipe, waiting with `poll` until
/// `deadline`.
fn read_exact(pipe: &mut ChildStdout, buf: &mut [u8], deadline: Instant) -> Result<(), ReadFail> {
    use rustix::event::{PollFd, PollFlags, Timespec, poll};

    let mut filled = 0;
    while filled < buf.len() {
        match pipe.read(&mut buf[filled..]) {
            Ok(0) => return Err(ReadFail::Eof),
            Ok(n) => filled += n,
            Err(e) if e.kind() == ErrorKind::WouldBlock => {
                let left = deadline.saturating_duration_since(Instant::now());
                if left.is_zero() {
                    return Err(ReadFail::Timeout);
                }
                let timeout = Timespec {
                    tv_sec: left.as_secs() as _,
                    tv_nsec: left.subsec_nanos().into(),
                };
                let mut fds = [PollFd::new(&*pipe, PollFlags::IN)];
                match poll(&mut fds, Some(&timeout)) {
                    Ok(_) | Err(rustix::io::Errno::INTR) => {}
                    Err(e) => return Err(ReadFail::Io(e.into())),
                }
            }
            Err(e) if e.kind() == ErrorKind::Interrupted => {}
            Err(e) => return Err(ReadFail::Io(e)),
        }
    }
    Ok(())
}
