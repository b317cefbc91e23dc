//! Fusing a live recording again from its raw channel (`ultrapose refuse`): the datagrams as they
//! arrived, in the batches the session took them in, through a fuser with other settings, into a
//! recording of sensor frames with each sample's origin (pose it again with `infer`). With the
//! session's own settings it gives the frames the session recorded.

use super::fuser::{FusedFrame, Fuser, FuserConfig};
use super::protocol::decode;
use crate::record::mcap_io::RecordError;
use crate::record::recording::{GapMark, Metadata};
use crate::record::{RecordingWriter, mcap_read, proto, topics};
use prost::Message;
use std::path::Path;

/// What a re-fusion took and made.
pub struct Refused {
    pub packets: u64,
    pub frames: u64,
}

/// Re-fuses `input`'s raw channel with `config` into `out` (whole or not at all).
pub fn refuse(input: &Path, out: &Path, config: FuserConfig) -> Result<Refused, RecordError> {
    let mut done = None;
    crate::staged::replace_file(out, |tmp| {
        done = Some(refuse_into(input, tmp, config)?);
        Ok::<(), RecordError>(())
    })?;
    Ok(done.expect("written"))
}

fn refuse_into(input: &Path, out: &Path, config: FuserConfig) -> Result<Refused, RecordError> {
    let metadata = std::cell::RefCell::new(Metadata::new());
    let mut fuser = Fuser::new(config);
    let (mut writer, mut batch, mut done) = (
        None,
        None,
        Refused {
            packets: 0,
            frames: 0,
        },
    );
    let write = |w: &mut RecordingWriter<_>, frames: Vec<FusedFrame>, done: &mut Refused| {
        for f in frames {
            if let Some(why) = &f.gap {
                let gap = GapMark {
                    frame: f.index,
                    sensor_time: f.frame.time,
                    frames: 1,
                    what: why.clone(),
                };
                w.write_gap(&gap, f.receive_ns)?;
            }
            w.write_frame(f.index, &f.frame, Some(&f.origins), f.receive_ns)?;
            done.frames += 1;
        }
        Ok::<_, RecordError>(())
    };
    mcap_read::for_each_message(
        input,
        |topic, _, _, data| {
            if topic != topics::RAW_PACKETS {
                return Ok(());
            }
            let bad = |msg: String| RecordError::Corrupt {
                file: input.to_owned(),
                msg,
            };
            let raw = proto::RawPacket::decode(data).map_err(|e| bad(e.to_string()))?;
            let packet = decode(&raw.datagram).map_err(|e| bad(format!("raw datagram: {e}")))?;
            if writer.is_none() {
                let mut meta = metadata.borrow().clone();
                let capture = meta.entry("capture".into()).or_default();
                capture.insert("refused_from".into(), input.display().to_string());
                capture.insert("fuser".into(), format!("{config:?}"));
                writer = Some(RecordingWriter::create(out, &meta)?);
            }
            let w = writer.as_mut().expect("created above");
            // the session fused after each batch: so does this pass
            if batch.is_some_and(|b| b != raw.batch) {
                write(w, fuser.ready(), &mut done)?;
            }
            batch = Some(raw.batch);
            fuser.push(&packet, raw.receive_ns);
            done.packets += 1;
            Ok(())
        },
        |m| {
            metadata.borrow_mut().insert(m.name, m.metadata);
        },
    )?;
    let Some(mut w) = writer else {
        return Err(RecordError::Lacks {
            file: input.to_owned(),
            msg: "no raw packets (only live recordings keep them)".into(),
        });
    };
    let mut rest = fuser.ready();
    rest.extend(fuser.finish());
    write(&mut w, rest, &mut done)?;
    w.finish()?;
    Ok(done)
}
