//! SlimeVR trackers in: ultrapose as the server side of the SlimeVR tracker protocol, so a user
//! stops the SlimeVR server and points the trackers at ultrapose. `packets` reads and writes the
//! datagrams; `server` keeps each tracker's connection (handshake, sensors, keep-alive) and turns
//! its rotations and accelerations into the session's packets; `replay` plays a recording as six
//! trackers would send it.

pub mod packets;
pub mod replay;
pub mod server;
