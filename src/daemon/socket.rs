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
//!   it onto the daemon's monotonic clock by its age, with two clock readings a batch.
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

/// Maps the kernel's wall-clock stamps of one batch onto a monotonic clock: each frame's time
/// is the batch's read time minus the frame's age.
#[derive(Debug, Clone, Copy)]
pub struct Stamps {
    read_mono: Instant,
    read_wall: SystemTime,
}

impl Stamps {
    /// The clocks now, just after a batch was read.
    pub fn now() -> Stamps {
        Stamps {
            read_mono: Instant::now(),
            read_wall: SystemTime::now(),
        }
    }

    /// The monotonic instant a frame with `stamp` arrived.
    pub fn arrival(&self, stamp: Option<SystemTime>) -> Instant {
        let age = stamp
            .and_then(|s| self.read_wall.duration_since(s).ok())
            .filter(|age| *age <= MAX_AGE)
            .unwrap_or(Duration::ZERO);
        self.read_mono.checked_sub(age).unwrap_or(self.read_mono)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_stamp_becomes_the_arrival_on_the_monotonic_clock_by_its_age() {
        let s = Stamps::now();
        let stamp = s.read_wall - Duration::from_millis(3);
        assert_eq!(
            s.read_mono.duration_since(s.arrival(Some(stamp))),
            Duration::from_millis(3)
        );
    }

    #[test]
    fn a_stamp_from_the_future_or_too_old_or_missing_takes_the_read_time() {
        let s = Stamps::now();
        for stamp in [
            Some(s.read_wall + Duration::from_millis(5)),
            Some(s.read_wall - Duration::from_secs(30)),
            None,
        ] {
            assert_eq!(s.arrival(stamp), s.read_mono, "{stamp:?}");
        }
    }
}
