//! A live session logged to a Rerun viewer as it poses (`live --rerun`): each posed frame's
//! skeleton, sensors, UWB pairs, MDS layout and inference time, and the session's status lines
//! as events, through the file export's logger and blueprint. Logging runs on its own thread
//! behind a short queue: when the viewer (or the link to it) is slower than the poser, frames are
//! dropped and counted, and posing never waits.

use crate::body::Skeleton;
use crate::body::fk::forward_kinematics;
use crate::live::session::LiveFrame;
use crate::record::rerun_log::{RerunError, RerunLogger, Target};
use crossbeam_channel::{Sender, TrySendError, bounded};
use std::thread::JoinHandle;

/// Frames waiting for the logger; beyond them frames are dropped.
pub const QUEUE_FRAMES: usize = 16;

enum Item {
    Frame(Box<LiveFrame>),
    Status(u64, f64, String),
}

pub struct LiveRerun {
    tx: Option<Sender<Item>>,
    thread: Option<JoinHandle<Result<u64, RerunError>>>,
    /// Frames and lines the queue had no room for.
    pub dropped: u64,
    /// The newest frame queued: index and sensor time, where status lines are logged.
    last: (u64, f64),
}

impl LiveRerun {
    /// A logger for `target` (a viewer spawned or connected to, or a file) on its own thread.
    pub fn new(target: Target) -> Result<Self, RerunError> {
        let logger = RerunLogger::new(target)?;
        let (tx, rx) = bounded::<Item>(QUEUE_FRAMES);
        let thread = std::thread::Builder::new()
            .name("rerun-live".into())
            .spawn(move || -> Result<u64, RerunError> {
                let skel = Skeleton::smpl_male();
                let mut logged = 0;
                for item in rx {
                    match item {
                        Item::Frame(f) => {
                            if let Some(e) = &f.estimates {
                                logger.log_estimates(e)?;
                            }
                            let Some(p) = &f.pose else { continue };
                            let pose = forward_kinematics(skel, &p.pose.local_rot, p.pose.root);
                            logger.log_frame(
                                f.index as usize,
                                &f.frame,
                                None,
                                Some(&pose),
                                p.layout,
                                None,
                                Some(p.pose.inference_ms),
                                None,
                            )?;
                            logged += 1;
                        }
                        Item::Status(index, t, line) => {
                            logger.event(index as usize, t, &line, false)?
                        }
                    }
                }
                logger.finish()?;
                Ok(logged)
            })
            .map_err(|e| RerunError::Flush(format!("cannot start the logging thread: {e}")))?;
        Ok(LiveRerun {
            tx: Some(tx),
            thread: Some(thread),
            dropped: 0,
            last: (0, 0.0),
        })
    }

    /// Queues a posed frame; a frame the queue has no room for is dropped.
    pub fn frame(&mut self, f: &LiveFrame) {
        if f.pose.is_none() {
            return;
        }
        self.last = (f.index, f.frame.time);
        self.offer(Item::Frame(Box::new(f.clone())));
    }

    /// Queues a status line, at the newest frame.
    pub fn status(&mut self, line: &str) {
        let (index, t) = self.last;
        self.offer(Item::Status(index, t, line.to_owned()));
    }

    fn offer(&mut self, item: Item) {
        let Some(tx) = &self.tx else { return };
        if let Err(TrySendError::Full(_) | TrySendError::Disconnected(_)) = tx.try_send(item) {
            self.dropped += 1;
        }
    }

    /// Logs what is queued, flushes and closes the stream; the frames logged.
    pub fn finish(mut self) -> Result<u64, RerunError> {
        drop(self.tx.take());
        match self.thread.take().expect("finished once").join() {
            Ok(r) => r,
            Err(_) => Err(RerunError::Flush("the logging thread panicked".into())),
        }
    }
}
