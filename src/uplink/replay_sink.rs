//! `frictiond replay --uplink`: a [`ReplaySink`] that passes everything on to another sink and
//! offers each output frame's state to the uplink, as the daemon does per output period. The
//! records carry the log's timestamps; a replay waits for room in the channel rather than drop.

use std::io;

use crate::estimator::Estimate;
use crate::gateway::pipeline::OutputFrame;
use crate::gateway::replay::ReplaySink;

use super::UplinkHandle;

pub struct UplinkSink<'a> {
    inner: &'a mut dyn ReplaySink,
    uplink: &'a mut UplinkHandle,
    last: Option<Estimate>,
}

impl<'a> UplinkSink<'a> {
    pub fn new(inner: &'a mut dyn ReplaySink, uplink: &'a mut UplinkHandle) -> Self {
        UplinkSink {
            inner,
            uplink,
            last: None,
        }
    }
}

impl ReplaySink for UplinkSink<'_> {
    fn estimate(&mut self, e: &Estimate) -> io::Result<()> {
        self.last = Some(*e);
        self.inner.estimate(e)
    }

    fn output(&mut self, o: &OutputFrame) -> io::Result<()> {
        self.uplink
            .offer_waiting(o.time, o.time, o.status, self.last.as_ref());
        self.inner.output(o)
    }

    fn progress(&mut self, lines: u64) {
        self.inner.progress(lines);
    }
}
