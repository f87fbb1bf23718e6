//! The live view: the Foxglove topics of [`crate::view`] served over the Foxglove
//! WebSocket protocol (the `foxglove` SDK's server, subprotocol `foxglove.sdk.v1`) at
//! `viewer.listen`.
//!
//! It runs inside the recorder process, which already drains every topic off the bus on
//! its own timer and builds these messages for the file: the 1 kHz services do nothing
//! more when a viewer connects. The SDK's server runs on its own threads; handing it a
//! message is a non-blocking push into each subscribed client's bounded queue, which
//! drops its oldest message when full, so a slow or stuck client loses frames and never
//! holds up the recorder (and the recorder never holds up the stack: the bus drops
//! samples a late subscriber has not taken).

use crate::view::{FOXGLOVE_ENCODING, FOXGLOVE_TOPICS};
use foxglove::{Context, PartialMetadata, RawChannel, WebSocketServer, WebSocketServerHandle};
use std::net::SocketAddr;
use std::sync::Arc;

/// Messages queued per client before the oldest is dropped (about 2 s of every topic at
/// its display rate).
pub const CLIENT_BACKLOG: usize = 512;

/// A running live server and its channels (one per [`FOXGLOVE_TOPICS`] entry).
pub struct Live {
    /// Held: the server and the channels keep only weak references to it.
    _ctx: Arc<Context>,
    channels: Vec<Arc<RawChannel>>,
    server: Option<WebSocketServerHandle>,
    addr: SocketAddr,
}

impl Live {
    /// Starts the server on `addr`. The error names the address (in use, not local...).
    pub fn start(addr: SocketAddr) -> Result<Live, String> {
        let ctx = Context::new();
        let channels = FOXGLOVE_TOPICS
            .iter()
            .map(|t| {
                ctx.channel_builder(t.name)
                    .message_encoding(FOXGLOVE_ENCODING)
                    .schema((t.schema)())
                    .build_raw()
                    .map_err(|e| format!("viewer channel {}: {e}", t.name))
            })
            .collect::<Result<Vec<_>, _>>()?;
        let server = WebSocketServer::new()
            .context(&ctx)
            .name("aerobat")
            .bind(addr.ip().to_string(), addr.port())
            .message_backlog_size(CLIENT_BACKLOG)
            .start_blocking()
            .map_err(|e| format!("viewer.listen = \"{addr}\": cannot serve there: {e}"))?;
        let addr = SocketAddr::new(addr.ip(), server.port());
        Ok(Live {
            _ctx: ctx,
            channels,
            server: Some(server),
            addr,
        })
    }

    /// The address served (the port the system chose when `listen` gave port 0).
    pub fn addr(&self) -> SocketAddr {
        self.addr
    }

    /// Sends one message of [`FOXGLOVE_TOPICS`]`[topic]` to the clients subscribed to it
    /// (none: nothing is done), with log time `stamp_ns`.
    pub fn send(&self, topic: usize, stamp_ns: u64, bytes: &[u8]) {
        if let Some(c) = self.channels.get(topic) {
            c.log_with_meta(
                bytes,
                PartialMetadata {
                    log_time: Some(stamp_ns),
                },
            );
        }
    }

    /// Clients connected now.
    pub fn clients(&self) -> usize {
        self.server.as_ref().map_or(0, |s| s.client_count())
    }
}

impl Drop for Live {
    fn drop(&mut self) {
        if let Some(s) = self.server.take() {
            // the shutdown handle is not awaited: the process is ending
            drop(s.stop());
        }
    }
}
