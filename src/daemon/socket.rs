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
//! - **A wake-up a step with a trigger message**: with `[output] step_on` the trigger message
//!   has a socket of its own, the only one the loop waits on; the other inputs queue on a
//!   second socket, read when a trigger frame comes (and at the tick), and the two are merged
//!   by their stamps. The daemon then wakes once a step, not once a frame: under emulation a
//!   wake-up (epoll, the switch between processes, tokio's clock readings) costs more than
//!   decoding the frame. On the fixed tick one socket passes every input, read as frames
//!   come. The frames go into a buffer the caller keeps, so nothing is allocated per frame.
//!
//! socketcan's own tokio socket reads one frame per await and has no non-blocking read with
//! a timestamp, so this wraps the crate's blocking socket, set non-blocking, in tokio's
//! `AsyncFd` itself.

use std::io;
use std::time::{Duration, Instant, SystemTime};

use socketcan::{CanFilter, CanFrame, CanSocket, Socket, SocketOptions};
use tokio::io::unix::AsyncFd;

/// The most frames one read takes from each socket, so a flood cannot starve the loop; at
/// 100 steps a second that is 25,600 input frames a second, more than a 1 Mbit/s bus carries.
pub const BATCH: usize = 256;

/// A frame as read, with the kernel's receive time on the wall clock (None if the kernel gave
/// none).
#[derive(Debug, Clone, Copy)]
pub struct Received {
    pub frame: CanFrame,
    pub stamp: Option<SystemTime>,
}

/// The socket (or, with a trigger message, the two sockets) on one interface.
pub struct BusSocket {
    /// The socket the loop waits on: every input and the error frames, or with a trigger
    /// message that message and the error frames. The frames are sent on it.
    wake: AsyncFd<CanSocket>,
    /// With a trigger message, the other inputs, read without waiting.
    rest: Option<CanSocket>,
}

impl BusSocket {
    /// A socket on `iface` that passes the `(id, extended)` inputs and error frames (every ID
    /// when `inputs` is empty), with receive timestamps on; with `trigger` (one of `inputs`),
    /// two: that message and the error frames, which [`BusSocket::read_batch`] waits on, and
    /// the other inputs.
    pub fn open(
        iface: &str,
        inputs: &[(u32, bool)],
        trigger: Option<(u32, bool)>,
    ) -> io::Result<BusSocket> {
        let (wake, rest) = match trigger {
            Some(id) => {
                let others: Vec<_> = (inputs.iter().copied()).filter(|&i| i != id).collect();
                (
                    open_filtered(iface, &[id], true)?,
                    Some(open_filtered(iface, &others, false)?),
                )
            }
            None => (open_filtered(iface, inputs, true)?, None),
        };
        // SAFETY: the socket owns its descriptor (an `OwnedFd`), which stays open and the same
        // until the `AsyncFd` drops it with the socket.
        let wake = unsafe { AsyncFd::register(wake)? };
        Ok(BusSocket { wake, rest })
    }

    /// Waits for frames (with a trigger message: for a trigger frame), then reads every frame
    /// queued on both sockets (see [`BusSocket::drain`]). Cancelled while waiting, it has read
    /// nothing.
    pub async fn read_batch(&self, batch: &mut Vec<Received>) -> io::Result<()> {
        loop {
            let mut ready = self.wake.readable().await?;
            batch.clear();
            let emptied = read_queued(ready.get_inner(), batch);
            if let Ok(true) = emptied {
                ready.clear_ready();
            }
            let rest = self.read_rest(batch);
            merge_by_stamp(batch);
            match (emptied, rest) {
                _ if !batch.is_empty() => return Ok(()),
                (Err(e), _) | (_, Err(e)) => return Err(e),
                _ => {}
            }
        }
    }

    /// Reads every frame queued (at most [`BATCH`] a socket) into `batch`, which it clears
    /// first, in the order of their stamps, without waiting. A failed read with frames
    /// already read returns those; the next call reports the error.
    pub fn drain(&self, batch: &mut Vec<Received>) -> io::Result<()> {
        batch.clear();
        let wake = read_queued(self.wake.get_ref(), batch);
        let rest = self.read_rest(batch);
        merge_by_stamp(batch);
        if batch.is_empty() {
            wake.and(rest).map(|_| ())
        } else {
            Ok(())
        }
    }

    fn read_rest(&self, batch: &mut Vec<Received>) -> io::Result<bool> {
        self.rest
            .as_ref()
            .map_or(Ok(true), |rest| read_queued(rest, batch))
    }

    /// Sends without waiting: a full queue (ENOBUFS, `WouldBlock`) is an error to count.
    pub fn try_write(&self, frame: &CanFrame) -> io::Result<()> {
        self.wake.get_ref().write_frame(frame)
    }
}

/// A non-blocking socket on `iface` with receive timestamps that passes the `(id, extended)`
/// frames (every ID when `ids` is empty and `errors`; none when it is empty otherwise), and
/// the error frames with `errors`.
fn open_filtered(iface: &str, ids: &[(u32, bool)], errors: bool) -> io::Result<CanSocket> {
    let socket = CanSocket::open(iface)?;
    let mut filters: Vec<CanFilter> = (ids.iter())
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
    if filters.is_empty() && errors {
        filters.push(CanFilter::new(0, 0));
    }
    if filters.is_empty() {
        socket.set_filter_drop_all()?;
    } else {
        socket.set_filters(&filters)?;
    }
    if errors {
        socket.set_error_filter_accept_all()?;
    }
    socket.set_recv_timestamp(true)?;
    socket.set_nonblocking(true)?;
    Ok(socket)
}

/// Appends the frames queued on `socket` to `batch`, at most [`BATCH`]; Ok(true) when the
/// queue is empty (the read would block). A failed read with frames already read is Ok: the
/// next read fails again.
fn read_queued(socket: &CanSocket, batch: &mut Vec<Received>) -> io::Result<bool> {
    let start = batch.len();
    while batch.len() - start < BATCH {
        match socket.read_frame_with_timestamps() {
            Ok((frame, stamps)) => batch.push(Received {
                frame,
                stamp: stamps.socket,
            }),
            Err(e) if e.kind() == io::ErrorKind::WouldBlock => return Ok(true),
            Err(_) if batch.len() > start => return Ok(false),
            Err(e) => return Err(e),
        }
    }
    Ok(false)
}

/// Puts the frames of two sockets in the order they reached the host: each socket's run is
/// in order already, so an insertion sort is a merge, and it allocates nothing. Frames
/// without a stamp (they take the time they were read) go last.
fn merge_by_stamp(batch: &mut [Received]) {
    let key = |r: &Received| (r.stamp.is_none(), r.stamp);
    for i in 1..batch.len() {
        let mut j = i;
        while j > 0 && key(&batch[j - 1]) > key(&batch[j]) {
            batch.swap(j - 1, j);
            j -= 1;
        }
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
///
/// The two readings of a pair are taken back to back: a wall reading taken after other work
/// would date every frame early by that work's time, and by a different amount after each
/// renewal. Even so a renewal moves the mapping by the readings' jitter (and NTP's slew), so
/// an arrival is never earlier than the last one: the frames keep their order on the bus,
/// and a trigger frame is never dated before the inputs sent ahead of it (which would make
/// them look newer than the step, and so stale).
#[derive(Debug, Clone)]
pub struct Stamps {
    mono: Instant,
    wall: SystemTime,
    last: Option<Instant>,
}

impl Stamps {
    /// A pair read now.
    pub fn now() -> Stamps {
        let mono = Instant::now();
        Stamps {
            mono,
            wall: SystemTime::now(),
            last: None,
        }
    }

    /// Reads the pair again, keeping the last arrival.
    pub fn renew(&mut self) {
        *self = Stamps {
            last: self.last,
            ..Stamps::now()
        };
    }

    pub fn is_older_than(&self, now: Instant, age: Duration) -> bool {
        now.saturating_duration_since(self.mono) >= age
    }

    /// The monotonic instant a frame with `stamp` arrived, `now` being the monotonic time it
    /// was read (and at least every earlier frame's read time): never after `now`, never
    /// before the last arrival.
    pub fn arrival(&mut self, now: Instant, stamp: Option<SystemTime>) -> Instant {
        let wall_now = self.wall + now.saturating_duration_since(self.mono);
        let age = stamp
            .and_then(|s| wall_now.duration_since(s).ok())
            .filter(|age| *age <= MAX_AGE)
            .unwrap_or(Duration::ZERO);
        let arrival = now.checked_sub(age).unwrap_or(now);
        let arrival = self.last.map_or(arrival, |last| arrival.max(last));
        self.last = Some(arrival);
        arrival
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_stamp_becomes_the_arrival_on_the_monotonic_clock_by_its_age() {
        let mut s = Stamps::now();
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
        let mut s = Stamps::now();
        let now = s.mono + Duration::from_millis(40);
        for stamp in [
            Some(s.wall + Duration::from_millis(45)),
            Some(s.wall - Duration::from_secs(30)),
            None,
        ] {
            assert_eq!(s.arrival(now, stamp), now, "{stamp:?}");
        }
    }

    #[test]
    fn a_renewal_that_moves_the_mapping_back_does_not_date_a_frame_before_the_last() {
        let mut s = Stamps::now();
        let now = s.mono + Duration::from_millis(40);
        // An input stamped 1 ms before it was read.
        let input = s.arrival(now, Some(s.wall + Duration::from_millis(39)));
        assert_eq!(now.duration_since(input), Duration::from_millis(1));
        // The renewed pair reads the wall clock 5 ms ahead of the old one (jitter, a slew):
        // the trigger frame sent 0.2 ms after the input would map 4.8 ms before it.
        let wall_ahead = s.wall + (now - s.mono) + Duration::from_millis(5);
        s = Stamps {
            mono: now,
            wall: wall_ahead,
            ..s
        };
        let stamp = s.wall - Duration::from_millis(5) - Duration::from_micros(800);
        let trigger = s.arrival(now, Some(stamp));
        assert_eq!(trigger, input, "kept in order");
        // Later frames map by the new pair again.
        let later = now + Duration::from_millis(10);
        let next = s.arrival(later, Some(s.wall + Duration::from_millis(9)));
        assert_eq!(later.duration_since(next), Duration::from_millis(1));
    }
}
