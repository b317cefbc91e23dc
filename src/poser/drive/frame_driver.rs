//! Either driver behind one interface, frames in and posed frames out, for the commands that
//! pose recordings (`infer`, `eval`, `bench`) whichever driver the user picks.

use super::offline::{PosedFrame, Poser, SequencePoser};
use super::online::{OnlinePoser, OnlineSettings};
use crate::settings::{DriverKind, SampleSettings};
use crate::signals::SensorFrame;

/// Which driver poses: the offline one, or the online one with a lookahead of k frames.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Driver {
    Offline,
    Online { lookahead: usize },
}

impl Driver {
    /// The online driver with this lookahead where `online`, else the offline one.
    pub fn pick(online: bool, lookahead: usize) -> Driver {
        match online {
            true => Driver::Online { lookahead },
            false => Driver::Offline,
        }
    }

    /// Which driver, as recordings name it.
    pub fn kind(self) -> DriverKind {
        match self {
            Driver::Offline => DriverKind::Offline,
            Driver::Online { .. } => DriverKind::Online,
        }
    }
}

/// The offline or the online driver, fed one frame at a time.
pub enum FrameDriver<'a> {
    Offline(SequencePoser<'a>),
    Online(OnlinePoser<'a>),
}

impl<'a> FrameDriver<'a> {
    pub fn new(
        poser: &'a Poser,
        settings: &SampleSettings,
        driver: Driver,
    ) -> candle_core::Result<Self> {
        Ok(match driver {
            Driver::Online { lookahead } => FrameDriver::Online(OnlinePoser::new(
                poser,
                OnlineSettings {
                    sample: settings.clone(),
                    lookahead,
                    ..Default::default()
                },
            )?),
            Driver::Offline => FrameDriver::Offline(SequencePoser::new(poser, settings.clone())),
        })
    }

    /// Takes the next frame; returns the frames posed now, in order (the online driver poses
    /// each frame at once, the offline one a window at a time).
    pub fn push(&mut self, frame: &SensorFrame) -> candle_core::Result<Vec<PosedFrame>> {
        Ok(match self {
            FrameDriver::Offline(d) => d.push(frame)?,
            FrameDriver::Online(d) => d.push(frame)?.into_iter().collect(),
        })
    }

    /// Poses the frames still held back; the sequence has ended.
    pub fn finish(self) -> candle_core::Result<Vec<PosedFrame>> {
        Ok(match self {
            FrameDriver::Offline(d) => d.finish()?,
            FrameDriver::Online(mut d) => d.finish(),
        })
    }
}
