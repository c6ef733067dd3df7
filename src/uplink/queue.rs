//! The store-and-forward queue: every record is on disk before it is published, and leaves
//! the queue only when the broker has acknowledged it (PUBACK) or when the queue is full and
//! it is the oldest (dropped, counted).
//!
//! Layout of the directory:
//! - `SEQ.seg` (SEQ: 20 digits, the first record's sequence number): segment files, one record
//!   a line, appended to and never rewritten. Each record's JSON carries its `seq`;
//! - `head`: the sequence number of the first record not yet acknowledged or dropped, replaced
//!   atomically (a temporary file, then rename).
//!
//! A segment is deleted once every record in it is behind the head. Durability: a record is
//! written to its segment (one `write` call) at once, so it survives the process being killed
//! (SIGKILL, a crash): the page cache keeps it. The segment is fsynced and the head written by
//! [`DiskQueue::sync`], which the uplink calls once a second and at shutdown, and a record is
//! published only once it is fsynced ([`DiskQueue::durable_end`]): a power loss can lose the
//! last second of records, but never one the broker has, so a restart never gives a number the
//! broker has seen to another record (a consumer that deduplicates by `seq` would drop it). It
//! can deliver again up to a second of records already acknowledged (at-least-once; duplicates
//! carry the same `seq`). The cost is up to a second more before a record is published.
//!
//! A damaged `head` (not a number) or a segment that cannot be read is reported in
//! [`Recovered`] and passed over, not fatal: the uplink is optional to the gateway, which must
//! start anyway (with `head` lost, what is on disk is sent again: at-least-once). Either way
//! numbering goes on past every number the broker may have had: past each segment on disk,
//! readable or not, and with `head` lost and no record on disk, from the time in
//! milliseconds, past any count a queue reaches (a gap, as dropped records make).
//!
//! A restart reads the segments from the head on. A line that does not parse (the last one
//! torn by a kill mid-write) is skipped and counted. New records go to a new segment.
//! Memory: the records from the head to the tail are also kept in memory (bounded by
//! `max_records`), so publishing never reads the disk.

use std::collections::{BTreeSet, VecDeque};
use std::fs::{self, File, OpenOptions};
use std::io::{self, Read, Write};
use std::path::{Path, PathBuf};

/// Records per segment file.
const SEGMENT_RECORDS: u64 = 1000;

/// What [`DiskQueue::open`] found.
#[derive(Debug, Default, Clone, Copy, PartialEq, Eq)]
pub struct Recovered {
    /// Records from an earlier run still to deliver.
    pub records: u64,
    /// Lines that were not a record (a write torn by a kill); skipped.
    pub unreadable_lines: u64,
    /// Recovered records beyond `max_records`, dropped oldest first.
    pub dropped: u64,
    /// `head` held no number (passed over: every record on disk is sent again).
    pub damaged_head: bool,
    /// Segment files that could not be read (passed over, left in place).
    pub unreadable_segments: u64,
}

/// A bounded, persistent FIFO of records, addressed by sequence number.
pub struct DiskQueue {
    dir: PathBuf,
    max_records: usize,
    /// The first record not acknowledged or dropped.
    head: u64,
    /// The next record's sequence number.
    next_seq: u64,
    /// Records `head..next_seq`, in order.
    records: VecDeque<Vec<u8>>,
    /// Acknowledged records past the head (a broker may acknowledge out of order).
    acked_ahead: BTreeSet<u64>,
    /// First sequence numbers of the segments on disk, oldest first.
    segments: VecDeque<u64>,
    /// The segment being appended to, with its record count; opened at the first push.
    current: Option<(File, u64)>,
    /// Changed since the last sync.
    head_dirty: bool,
    data_dirty: bool,
    /// Records dropped because the queue was full, since open.
    dropped: u64,
    /// The records below this one are on disk durably (fsynced): the ones to publish.
    durable_end: u64,
    /// The entries of `records` that hold a record (the others are numbers without one).
    stored: usize,
}

/// The part of a record the queue reads back.
#[derive(serde::Deserialize)]
struct Seq {
    seq: u64,
}

impl DiskQueue {
    /// Opens (creating) the queue in `dir`, with what an earlier run left.
    pub fn open(dir: &Path, max_records: usize) -> io::Result<(DiskQueue, Recovered)> {
        fs::create_dir_all(dir).map_err(|e| at(dir, e))?;
        let head_path = dir.join("head");
        let mut recovered = Recovered::default();
        let head_file = match fs::read_to_string(&head_path) {
            Ok(text) => text.trim().parse::<u64>().unwrap_or_else(|_| {
                recovered.damaged_head = true;
                0
            }),
            Err(e) if e.kind() == io::ErrorKind::NotFound => 0,
            Err(e) if e.kind() == io::ErrorKind::InvalidData => {
                recovered.damaged_head = true;
                0
            }
            Err(e) => return Err(at(&head_path, e)),
        };
        let mut segments: Vec<u64> = Vec::new();
        for entry in fs::read_dir(dir).map_err(|e| at(dir, e))? {
            let name = entry.map_err(|e| at(dir, e))?.file_name();
            if let Some(first) = name
                .to_str()
                .and_then(|n| n.strip_suffix(".seg"))
                .and_then(|n| n.parse::<u64>().ok())
            {
                segments.push(first);
            }
        }
        segments.sort_unstable();
        let mut records: VecDeque<(u64, Vec<u8>)> = VecDeque::new();
        let mut last_seq = None;
        // Numbers from every segment's first on are taken, whether it can be read or not: one
        // that cannot is left where it is, out of the queue's keeping, and its records may
        // have had any number up to the next segment's.
        let mut floor = 0;
        let mut readable = Vec::with_capacity(segments.len());
        for &first in &segments {
            let Ok(bytes) = read_segment(&segment_path(dir, first)) else {
                recovered.unreadable_segments += 1;
                floor = floor.max(first + SEGMENT_RECORDS);
                continue;
            };
            floor = floor.max(first);
            readable.push(first);
            for line in bytes.split(|&b| b == b'\n').filter(|l| !l.is_empty()) {
                match serde_json::from_slice::<Seq>(line) {
                    // Only increasing numbers: a repeated or older one is not ours to send again.
                    Ok(Seq { seq }) if last_seq.is_none_or(|l| seq > l) => {
                        last_seq = Some(seq);
                        if seq >= head_file {
                            records.push_back((seq, line.to_vec()));
                        }
                    }
                    _ => recovered.unreadable_lines += 1,
                }
            }
        }
        // Records are contiguous from the head: a gap (a torn line) is filled by what follows.
        let head = records.front().map_or(head_file, |(s, _)| *s);
        // Never a number the broker may have had: past every record and segment on disk, and
        // with `head` lost and nothing on disk, past any count a queue could have reached (the
        // time in milliseconds: a gap, which consumers take as dropped records).
        let lost_count = if recovered.damaged_head && last_seq.is_none() {
            std::time::SystemTime::now()
                .duration_since(std::time::UNIX_EPOCH)
                .map_or(0, |d| d.as_millis() as u64)
        } else {
            0
        };
        let next_seq = (last_seq.map_or(head_file, |l| l + 1).max(head))
            .max(floor)
            .max(lost_count);
        let mut queue = DiskQueue {
            dir: dir.to_path_buf(),
            max_records,
            head,
            next_seq,
            records: VecDeque::new(),
            acked_ahead: BTreeSet::new(),
            segments: readable.into(),
            current: None,
            head_dirty: head != head_file,
            data_dirty: false,
            dropped: 0,
            // What an earlier run left was fsynced above.
            durable_end: next_seq,
            stored: 0,
        };
        // Keep the recovered sequence numbers; a number missing from the run (a torn line) is
        // delivered as nothing: an empty entry is skipped by `pending`.
        let mut expected = head;
        for (seq, line) in records {
            while expected < seq {
                queue.records.push_back(Vec::new());
                expected += 1;
            }
            queue.records.push_back(line);
            expected += 1;
        }
        // The records run from the head to the next number: past a damage, nothing is
        // pending from where nothing was recovered, and the numbers skipped are empty.
        if queue.records.is_empty() {
            queue.head_dirty |= queue.head != next_seq;
            queue.head = next_seq;
        } else {
            while expected < next_seq {
                queue.records.push_back(Vec::new());
                expected += 1;
            }
        }
        queue.stored = queue.records.iter().filter(|r| !r.is_empty()).count();
        recovered.records = queue.stored as u64;
        recovered.dropped = queue.enforce_bound();
        queue.dropped = 0;
        queue.delete_passed_segments()?;
        Ok((queue, recovered))
    }

    /// The sequence number the next pushed record must carry.
    pub fn next_seq(&self) -> u64 {
        self.next_seq
    }

    /// The records below this number are fsynced: only they are published (see the module
    /// doc).
    pub fn durable_end(&self) -> u64 {
        self.durable_end
    }

    /// The first record not acknowledged or dropped.
    pub fn head(&self) -> u64 {
        self.head
    }

    /// Records waiting for their acknowledgement (numbers with no record, from a torn line
    /// or a damaged queue, are not counted).
    pub fn len(&self) -> usize {
        self.stored
    }

    pub fn is_empty(&self) -> bool {
        self.stored == 0
    }

    /// Records dropped because the queue was full, since open.
    pub fn dropped(&self) -> u64 {
        self.dropped
    }

    /// Appends the record numbered [`DiskQueue::next_seq`] (its JSON, no newline) to disk and
    /// the queue. Returns how many of the oldest records were dropped to make room.
    pub fn push(&mut self, record: Vec<u8>) -> io::Result<u64> {
        let seq = self.next_seq;
        if !matches!(&self.current, Some((_, count)) if *count < SEGMENT_RECORDS) {
            self.rotate(seq)?;
        }
        let (file, count) = self.current.as_mut().expect("a segment is open");
        let mut line = Vec::with_capacity(record.len() + 1);
        line.extend_from_slice(&record);
        line.push(b'\n');
        // One write call: a kill leaves the line whole or torn at the end, never interleaved.
        file.write_all(&line).map_err(|e| at(&self.dir, e))?;
        *count += 1;
        self.data_dirty = true;
        self.next_seq += 1;
        self.records.push_back(record);
        self.stored += 1;
        let dropped = self.enforce_bound();
        self.dropped += dropped;
        Ok(dropped)
    }

    /// The record `seq`, if it is still queued.
    pub fn get(&self, seq: u64) -> Option<&[u8]> {
        let i = usize::try_from(seq.checked_sub(self.head)?).ok()?;
        self.records.get(i).map(Vec::as_slice)
    }

    /// The first queued record at or after `seq` that has content, with its number.
    pub fn pending(&self, seq: u64) -> Option<(u64, &[u8])> {
        let mut s = seq.max(self.head);
        while let Some(r) = self.get(s) {
            if !r.is_empty() && !self.acked_ahead.contains(&s) {
                return Some((s, r));
            }
            s += 1;
        }
        None
    }

    /// The broker has the record `seq`: it leaves the queue (once every older one has too).
    pub fn ack(&mut self, seq: u64) {
        if seq < self.head || seq >= self.next_seq {
            return;
        }
        self.acked_ahead.insert(seq);
        while self.acked_ahead.remove(&self.head) {
            self.pop_front();
        }
    }

    /// Fsyncs the segment being written and writes the head, if either changed; deletes the
    /// segments the head has passed.
    pub fn sync(&mut self) -> io::Result<()> {
        if self.data_dirty {
            if let Some((file, _)) = &self.current {
                file.sync_data().map_err(|e| at(&self.dir, e))?;
            }
            self.data_dirty = false;
        }
        // The segments before the current one were fsynced as they were closed.
        self.durable_end = self.next_seq;
        if self.head_dirty {
            let path = self.dir.join("head");
            let tmp = self.dir.join("head.tmp");
            let mut f = File::create(&tmp).map_err(|e| at(&tmp, e))?;
            writeln!(f, "{}", self.head).map_err(|e| at(&tmp, e))?;
            f.sync_data().map_err(|e| at(&tmp, e))?;
            fs::rename(&tmp, &path).map_err(|e| at(&path, e))?;
            self.head_dirty = false;
        }
        self.delete_passed_segments()
    }

    /// Removes the head's entry; true if it held a record.
    fn pop_front(&mut self) -> bool {
        let held = self.records.pop_front().is_some_and(|r| !r.is_empty());
        self.stored -= usize::from(held);
        self.head += 1;
        self.head_dirty = true;
        held
    }

    /// Drops the oldest records beyond the bound; returns how many.
    fn enforce_bound(&mut self) -> u64 {
        let mut dropped = 0;
        while self.stored > self.max_records {
            let seq = self.head;
            self.acked_ahead.remove(&seq);
            dropped += u64::from(self.pop_front());
        }
        // Acknowledged ones now at the head leave too.
        while self.acked_ahead.remove(&self.head) {
            self.pop_front();
        }
        dropped
    }

    /// A new segment starting at `first`.
    fn rotate(&mut self, first: u64) -> io::Result<()> {
        if let Some((file, _)) = self.current.take() {
            file.sync_data().map_err(|e| at(&self.dir, e))?;
        }
        let path = segment_path(&self.dir, first);
        // A segment of that name holds no record we keep (its records would be numbered from
        // `first` on, and `first` is new): start it afresh.
        let file = OpenOptions::new()
            .create(true)
            .write(true)
            .truncate(true)
            .open(&path)
            .map_err(|e| at(&path, e))?;
        if self.segments.back() != Some(&first) {
            self.segments.push_back(first);
        }
        self.current = Some((file, 0));
        Ok(())
    }

    /// Deletes the segments whose records are all behind the head (never the one being
    /// written).
    fn delete_passed_segments(&mut self) -> io::Result<()> {
        while self.segments.len() >= 2 && self.segments[1] <= self.head {
            let first = self.segments.pop_front().expect("two segments");
            let path = segment_path(&self.dir, first);
            match fs::remove_file(&path) {
                Ok(()) => {}
                Err(e) if e.kind() == io::ErrorKind::NotFound => {}
                Err(e) => return Err(at(&path, e)),
            }
        }
        Ok(())
    }
}

/// A segment's bytes, fsynced first: what an earlier run wrote may be in the page cache only
/// (after a kill, not a power loss), and it is published once read back. An error for
/// anything but a regular file.
fn read_segment(path: &Path) -> io::Result<Vec<u8>> {
    let mut file = File::open(path)?;
    if !file.metadata()?.is_file() {
        return Err(io::Error::new(io::ErrorKind::InvalidInput, "not a file"));
    }
    file.sync_data()?;
    let mut bytes = Vec::new();
    file.read_to_end(&mut bytes)?;
    Ok(bytes)
}

fn segment_path(dir: &Path, first: u64) -> PathBuf {
    dir.join(format!("{first:020}.seg"))
}

/// The error with the path it is about.
fn at(path: &Path, e: io::Error) -> io::Error {
    io::Error::new(e.kind(), format!("{}: {e}", path.display()))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn record(seq: u64) -> Vec<u8> {
        format!("{{\"seq\":{seq},\"x\":\"{}\"}}", "y".repeat(20)).into_bytes()
    }

    fn push_n(q: &mut DiskQueue, n: u64) {
        for _ in 0..n {
            let seq = q.next_seq();
            q.push(record(seq)).unwrap();
        }
    }

    fn seqs_pending(q: &DiskQueue) -> Vec<u64> {
        let mut out = Vec::new();
        let mut s = q.head();
        while let Some((seq, r)) = q.pending(s) {
            let parsed: Seq = serde_json::from_slice(r).unwrap();
            assert_eq!(parsed.seq, seq);
            out.push(seq);
            s = seq + 1;
        }
        out
    }

    #[test]
    fn records_leave_only_when_acknowledged_and_in_order() {
        let dir = tempfile::tempdir().unwrap();
        let (mut q, _) = DiskQueue::open(dir.path(), 100).unwrap();
        push_n(&mut q, 5);
        q.ack(2);
        assert_eq!(q.head(), 0);
        q.ack(0);
        q.ack(1);
        assert_eq!(q.head(), 3);
        assert_eq!(seqs_pending(&q), vec![3, 4]);
    }

    #[test]
    fn a_full_queue_drops_the_oldest_and_counts_them() {
        let dir = tempfile::tempdir().unwrap();
        let (mut q, _) = DiskQueue::open(dir.path(), 10).unwrap();
        push_n(&mut q, 25);
        assert_eq!(q.dropped(), 15);
        assert_eq!(seqs_pending(&q), (15..25).collect::<Vec<_>>());
    }

    #[test]
    fn a_reopened_queue_has_what_was_not_acknowledged_even_unsynced() {
        let dir = tempfile::tempdir().unwrap();
        {
            let (mut q, _) = DiskQueue::open(dir.path(), 10_000).unwrap();
            push_n(&mut q, 2500);
            for s in 0..1700 {
                q.ack(s);
            }
            q.sync().unwrap();
            // Acknowledged after the last sync: delivered again after a restart.
            for s in 1700..1800 {
                q.ack(s);
            }
            // Dropped without sync, as a kill would.
        }
        let (mut q, recovered) = DiskQueue::open(dir.path(), 10_000).unwrap();
        assert_eq!(recovered.records, 800);
        assert_eq!(q.head(), 1700);
        assert_eq!(seqs_pending(&q), (1700..2500).collect::<Vec<_>>());
        // Numbering goes on, and the passed segment (0..1000) is gone.
        assert_eq!(q.next_seq(), 2500);
        assert!(!segment_path(dir.path(), 0).exists());
        push_n(&mut q, 1);
        assert_eq!(q.len(), 801);
    }

    #[test]
    fn a_record_is_published_only_once_on_disk_durably() {
        let dir = tempfile::tempdir().unwrap();
        let (mut q, _) = DiskQueue::open(dir.path(), 100).unwrap();
        push_n(&mut q, 3);
        assert_eq!(q.durable_end(), 0, "written, not yet fsynced");
        q.sync().unwrap();
        assert_eq!(q.durable_end(), 3);
        push_n(&mut q, 2);
        assert_eq!(q.durable_end(), 3);
        drop(q);
        // What a restart reads back is on disk.
        let (q, _) = DiskQueue::open(dir.path(), 100).unwrap();
        assert_eq!(q.durable_end(), 5);
    }

    #[test]
    fn a_damaged_head_or_segment_is_passed_over_not_fatal() {
        let dir = tempfile::tempdir().unwrap();
        {
            let (mut q, _) = DiskQueue::open(dir.path(), 100).unwrap();
            push_n(&mut q, 5);
            q.ack(0);
            q.ack(1);
            q.sync().unwrap();
        }
        assert_eq!(fs::read_to_string(dir.path().join("head")).unwrap(), "2\n");
        fs::write(dir.path().join("head"), "").unwrap();
        // A "segment" that is a directory cannot be read.
        fs::create_dir(segment_path(dir.path(), 9000)).unwrap();
        let (mut q, recovered) = DiskQueue::open(dir.path(), 100).unwrap();
        assert!(recovered.damaged_head);
        assert_eq!(recovered.unreadable_segments, 1);
        // The head is lost: every record on disk is delivered again; new numbers start past
        // any the unreadable segment may have held, and the bound counts records only.
        assert_eq!(seqs_pending(&q), vec![0, 1, 2, 3, 4]);
        push_n(&mut q, 1);
        assert_eq!(seqs_pending(&q), vec![0, 1, 2, 3, 4, 10_000]);
        assert_eq!(q.len(), 6);
        assert!(segment_path(dir.path(), 9000).is_dir(), "left where it was");
    }

    #[test]
    fn a_damaged_queue_never_gives_out_a_number_the_broker_may_have() {
        // The head lost and every segment gone (all acknowledged): numbering goes on past any
        // count a queue could have reached, not from 0.
        let dir = tempfile::tempdir().unwrap();
        {
            let (mut q, _) = DiskQueue::open(dir.path(), 100).unwrap();
            push_n(&mut q, 1200);
            for s in 0..1200 {
                q.ack(s);
            }
            q.sync().unwrap();
        }
        // The segments gone too (removed by hand, say).
        for entry in fs::read_dir(dir.path()).unwrap() {
            let path = entry.unwrap().path();
            if path.extension().is_some_and(|e| e == "seg") {
                fs::remove_file(path).unwrap();
            }
        }
        fs::write(dir.path().join("head"), "garbage").unwrap();
        let (mut q, recovered) = DiskQueue::open(dir.path(), 100).unwrap();
        assert!(recovered.damaged_head);
        let next = q.next_seq();
        assert!(next > 1_600_000_000_000, "{next}");
        assert!(q.is_empty());
        push_n(&mut q, 2);
        assert_eq!(seqs_pending(&q), vec![next, next + 1]);
        // An unreadable last segment: past every number it may have held.
        let dir = tempfile::tempdir().unwrap();
        {
            let (mut q, _) = DiskQueue::open(dir.path(), 10_000).unwrap();
            push_n(&mut q, 3);
            q.sync().unwrap();
        }
        fs::create_dir(segment_path(dir.path(), 1000)).unwrap();
        let (mut q, _) = DiskQueue::open(dir.path(), 10_000).unwrap();
        assert_eq!(q.next_seq(), 2000);
        push_n(&mut q, 1);
        assert_eq!(seqs_pending(&q), vec![0, 1, 2, 2000]);
    }

    #[test]
    fn a_torn_last_line_is_skipped_and_counted() {
        let dir = tempfile::tempdir().unwrap();
        {
            let (mut q, _) = DiskQueue::open(dir.path(), 100).unwrap();
            push_n(&mut q, 3);
        }
        let seg = segment_path(dir.path(), 0);
        let mut f = OpenOptions::new().append(true).open(&seg).unwrap();
        f.write_all(b"{\"seq\":3,\"x\":\"yy").unwrap();
        drop(f);
        let (mut q, recovered) = DiskQueue::open(dir.path(), 100).unwrap();
        assert_eq!((recovered.records, recovered.unreadable_lines), (3, 1));
        assert_eq!(q.next_seq(), 3);
        push_n(&mut q, 2);
        drop(q);
        let (q, recovered) = DiskQueue::open(dir.path(), 100).unwrap();
        assert_eq!((recovered.records, recovered.unreadable_lines), (5, 1));
        assert_eq!(seqs_pending(&q), vec![0, 1, 2, 3, 4]);
    }

    #[test]
    fn a_smaller_bound_after_a_restart_drops_the_oldest_recovered() {
        let dir = tempfile::tempdir().unwrap();
        {
            let (mut q, _) = DiskQueue::open(dir.path(), 100).unwrap();
            push_n(&mut q, 50);
        }
        let (q, recovered) = DiskQueue::open(dir.path(), 20).unwrap();
        assert_eq!((recovered.records, recovered.dropped), (50, 30));
        assert_eq!(seqs_pending(&q), (30..50).collect::<Vec<_>>());
    }
}
