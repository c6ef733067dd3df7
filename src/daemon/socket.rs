//! The daemon's SocketCAN socket: kernel filters, the kernel's receive timestamps, and reads
//! in batches.
//!
//! - **Filters**: the kernel passes only the pipeline's input IDs and error frames, so the
//!   rest of the bus never wakes the daemon.
//! - **Timestamps**: `SO_TIMESTAMPNS` makes the kernel stamp each frame when it arrives, and
//!   `recvmsg` hands the stamp over with the frame (socketcan 4's
//!   `Socket::read_frame_with_timestamps`, which reads into stack buffers). A frame's time is
//!   then when it reached the host, not when the daemon got round to reading it: a frame that
//!   waited behind others, or behind a busy loop, keeps its own time, and the estimator's dt
//!   is the time between frames on the bus. The stamp is on the wall clock; [`Stamps`] moves
//!   it onto the daemon's monotonic clock by its age, with one clock reading a batch.
//! - **Batches**: one wake-up reads every frame queued (until `WouldBlock`, at most
//!   [`BATCH`]) into a buffer the caller keeps, so nothing is allocated per frame and a burst
//!   costs one wake-up, not one each.
//!
//! socketcan's own tokio socket reads one frame per await and has no non-blocking read with
//! a timestamp, so this wraps the crate's blocking socket, set non-blocking, in tokio's
//! `AsyncFd` itself.

use std::io;
use std::time::{Duration, Instant, SystemTime};

use socketcan::{CanFilter, CanFrame, Socket, SocketOptions};
use tokio::io::unix::AsyncFd;

/// The most frames one wake-up reads, so a flood cannot starve the tick.
pub const BATCH: usize = 64;

/// A frame as read, with the kernel's receive time on the wall clock (None if the kernel gave
/// none).
#[derive(Debug, Clone, Copy)]
pub struct Received {
    pub frame: CanFrame,
    pub stamp: Option<SystemTime>,
}

/// The socket on one interface.
pub struct BusSocket {
    fd: AsyncFd<socketcan::CanSocket>,
}

impl BusSocket {
    /// A socket on `iface` that passes the `(id, extended)` inputs and error frames (every ID
    /// when `inputs` is empty), with receive timestamps on.
    pub fn open(iface: &str, inputs: &[(u32, bool)]) -> io::Result<BusSocket> {
        let socket = socketcan::CanSocket::open(iface)?;
        let mut filters: Vec<CanFilter> = (inputs.iter())
            .map(|&(id, extended)| {
                if extended {
                    CanFilter::new(
                        id | libc::CAN_EFF_FLAG,
                        libc::CAN_EFF_MASK | libc::CAN_EFF_FLAG,
                    )
                } else {
                    // The EFF flag in the mask, so a standard filter does not pass extended IDs.
                    CanFilter::new(id, libc::CAN_SFF_MASK | libc::CAN_EFF_FLAG)
                }
            })
            .collect();
        if filters.is_empty() {
            filters.push(CanFilter::new(0, 0));
        }
        socket.set_filters(&filters)?;
        socket.set_error_filter_accept_all()?;
        socket.set_recv_timestamp(true)?;
        socket.set_nonblocking(true)?;
        // SAFETY: the socket owns its descriptor (an `OwnedFd`), which stays open and the same
        // until the `AsyncFd` drops it with the socket.
        let fd = unsafe { AsyncFd::register(socket)? };
        Ok(BusSocket { fd })
    }

    /// Waits for frames, then reads all that are queued (at most [`BATCH`]) into `batch`,
    /// which it clears first. A failed read with frames already read returns those; the next
    /// call reports the error. Cancelled while waiting, it has read nothing.
    pub async fn read_batch(&self, batch: &mut Vec<Received>) -> io::Result<()> {
        batch.clear();
        loop {
            let mut ready = self.fd.readable().await?;
            while batch.len() < BATCH {
                match ready.get_inner().read_frame_with_timestamps() {
                    Ok((frame, stamps)) => batch.push(Received {
                        frame,
                        stamp: stamps.socket,
                    }),
                    Err(e) if e.kind() == io::ErrorKind::WouldBlock => {
                        ready.clear_ready();
                        break;
                    }
                    Err(_) if !batch.is_empty() => return Ok(()),
                    Err(e) => return Err(e),
                }
            }
            if !batch.is_empty() {
                return Ok(());
            }
        }
    }

    /// Sends without waiting: a full queue (ENOBUFS, `WouldBlock`) is an error to count.
    pub fn try_write(&self, frame: &CanFrame) -> io::Result<()> {
        self.fd.get_ref().write_frame(frame)
    }
}

/// The longest a frame may have waited in the socket; an older stamp (or one from the future)
/// means the wall clock was set meanwhile, and the frame takes the time it was read.
const MAX_AGE: Duration = Duration::from_secs(1);

/// The wall clock read beside the monotonic one, to map the kernel's wall-clock stamps onto
/// the monotonic clock: a frame's age is the wall time now (from the monotonic time now)
/// less its stamp, and its time is the monotonic time now less its age. Clock readings are
/// dear under emulation (the guest's HPET), so a batch reads only the monotonic clock, and
/// the pair is renewed now and then.
#[derive(Debug, Clone, Copy)]
pub struct Stamps {
    mono: Instant,
    wall: SystemTime,
}

impl Stamps {
    /// The pair, with the monotonic reading `mono` just taken.
    pub fn at(mono: Instant) -> Stamps {
        Stamps {
            mono,
            wall: SystemTime::now(),
        }
    }

    pub fn is_older_than(&self, now: Instant, age: Duration) -> bool {
        now.saturating_duration_since(self.mono) >= age
    }

    /// The monotonic instant a frame with `stamp` arrived, `now` being the monotonic time it
    /// was read.
    pub fn arrival(&self, now: Instant, stamp: Option<SystemTime>) -> Instant {
        let wall_now = self.wall + now.saturating_duration_since(self.mono);
        let age = stamp
            .and_then(|s| wall_now.duration_since(s).ok())
            .filter(|age| *age <= MAX_AGE)
            .unwrap_or(Duration::ZERO);
        now.checked_sub(age).unwrap_or(now)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_stamp_becomes_the_arrival_on_the_monotonic_clock_by_its_age() {
        let s = Stamps::at(Instant::now());
        // Read 40 ms after the pair was taken, a frame stamped 3 ms before that.
        let now = s.mono + Duration::from_millis(40);
        let stamp = s.wall + Duration::from_millis(37);
        assert_eq!(
            now.duration_since(s.arrival(now, Some(stamp))),
            Duration::from_millis(3)
        );
    }

    #[test]
    fn a_stamp_from_the_future_or_too_old_or_missing_takes_the_read_time() {
        let s = Stamps::at(Instant::now());
        let now = s.mono + Duration::from_millis(40);
        for stamp in [
            Some(s.wall + Duration::from_millis(45)),
            Some(s.wall - Duration::from_secs(30)),
            None,
        ] {
            assert_eq!(s.arrival(now, stamp), now, "{stamp:?}");
        }
    }
}
