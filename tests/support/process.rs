//! A child process stopped with SIGTERM, its output read as it comes.

use std::io::{BufRead, BufReader, Read};
use std::process::{Child, Command, ExitStatus};
use std::thread;
use std::time::{Duration, Instant};

/// A child process that is stopped with SIGTERM (and killed if it does not stop). Its piped
/// stdout and stderr are read on threads as they come, so a chatty child never blocks on a
/// full pipe (candump would then not even see its SIGTERM).
pub struct Process {
    pub child: Child,
    name: String,
    stdout: Option<Captured>,
    stderr: Option<Captured>,
}

/// Lines of one stream, collected on a thread.
struct Captured {
    lines: std::sync::Arc<std::sync::Mutex<Vec<String>>>,
    done: Option<thread::JoinHandle<()>>,
}

impl Captured {
    fn start(stream: impl Read + Send + 'static) -> Captured {
        let lines = std::sync::Arc::new(std::sync::Mutex::new(Vec::new()));
        let sink = lines.clone();
        let done = thread::spawn(move || {
            for line in BufReader::new(stream).lines().map_while(Result::ok) {
                sink.lock().unwrap().push(line);
            }
        });
        Captured {
            lines,
            done: Some(done),
        }
    }

    fn text(&mut self) -> String {
        if let Some(d) = self.done.take() {
            let _ = d.join();
        }
        self.lines.lock().unwrap().join("\n")
    }

    fn contains(&self, pattern: &str) -> bool {
        self.lines
            .lock()
            .unwrap()
            .iter()
            .any(|l| l.contains(pattern))
    }
}

impl Process {
    pub fn spawn(command: &mut Command) -> Process {
        let name = format!("{command:?}");
        let mut child = command
            .spawn()
            .unwrap_or_else(|e| panic!("cannot start {name}: {e}"));
        let stdout = child.stdout.take().map(Captured::start);
        let stderr = child.stderr.take().map(Captured::start);
        Process {
            child,
            name,
            stdout,
            stderr,
        }
    }

    /// Waits until a line of stderr contains `pattern` (the child is up), or fails the test.
    pub fn wait_for_stderr(&self, pattern: &str, timeout: Duration) {
        let deadline = Instant::now() + timeout;
        let err = self.stderr.as_ref().expect("stderr piped");
        while !err.contains(pattern) {
            assert!(
                Instant::now() < deadline,
                "{} did not print {pattern:?} within {timeout:?} ({}); its stderr so far:\n{}",
                self.name,
                self.state(),
                err.lines.lock().unwrap().join("\n")
            );
            thread::sleep(Duration::from_millis(20));
        }
    }

    /// The child's state letter from /proc (R, S, Z once it has exited), or "gone": for messages.
    fn state(&self) -> String {
        // try_wait needs &mut; /proc says as much without reaping the child.
        match std::fs::read_to_string(format!("/proc/{}/stat", self.child.id())) {
            Ok(stat) => stat
                .rsplit_once(") ")
                .and_then(|(_, rest)| rest.split(' ').next())
                .map(|state| format!("state {state}"))
                .unwrap_or_else(|| "running".into()),
            Err(_) => "gone".into(),
        }
    }

    /// Sends SIGTERM and waits up to `grace` for the exit.
    pub fn terminate(&mut self, grace: Duration) -> ExitStatus {
        // SAFETY: kill(2) on our own child's pid has no memory-safety preconditions.
        unsafe {
            libc::kill(self.child.id() as libc::pid_t, libc::SIGTERM);
        }
        self.wait(grace)
    }

    /// Waits up to `timeout` for the exit; kills the process and fails the test after that.
    pub fn wait(&mut self, timeout: Duration) -> ExitStatus {
        let deadline = Instant::now() + timeout;
        loop {
            match self.child.try_wait() {
                Ok(Some(status)) => return status,
                Ok(None) if Instant::now() < deadline => thread::sleep(Duration::from_millis(10)),
                Ok(None) => {
                    let _ = self.child.kill();
                    let _ = self.child.wait();
                    panic!("{} did not exit within {timeout:?}", self.name);
                }
                Err(e) => panic!("waiting for {}: {e}", self.name),
            }
        }
    }

    /// All of stdout (after the exit: it waits for the stream to close).
    pub fn stdout_text(&mut self) -> String {
        self.stdout.as_mut().map(Captured::text).unwrap_or_default()
    }

    /// The lines of stdout so far (the child may still run).
    pub fn stdout_lines(&self) -> Vec<String> {
        self.stdout
            .as_ref()
            .map(|c| c.lines.lock().unwrap().clone())
            .unwrap_or_default()
    }

    /// The lines of stderr so far (the child may still run).
    pub fn stderr_lines(&self) -> Vec<String> {
        self.stderr
            .as_ref()
            .map(|c| c.lines.lock().unwrap().clone())
            .unwrap_or_default()
    }

    /// All of stderr (after the exit).
    pub fn stderr_text(&mut self) -> String {
        self.stderr.as_mut().map(Captured::text).unwrap_or_default()
    }
}

impl Drop for Process {
    fn drop(&mut self) {
        if let Ok(None) = self.child.try_wait() {
            let _ = self.child.kill();
            let _ = self.child.wait();
        }
    }
}
