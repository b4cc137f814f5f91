//! The Zenoh endpoint of a process of the run (`world-server serve`, `agent`), from its
//! transport options (`shared::transport::TransportArgs`): connect to the coordinator,
//! listen where others must reach it.

use crate::{listens, net, ZenohOptions};
use shared::transport::{Peer, SwarmLayout, TransportArgs};

/// Why a process cannot open its Zenoh endpoint.
#[derive(Debug, thiserror::Error)]
pub enum ArgsError {
    #[error("--transport zenoh needs --connect ENDPOINT (the coordinator's)")]
    NoConnect,
    #[error(transparent)]
    Endpoint(#[from] net::EndpointError),
}

/// The Zenoh options of `me`'s endpoint: connect to the coordinator, listen (where
/// others must reach this process) on the address that faces it.
pub fn zenoh_options(
    args: &TransportArgs,
    layout: &SwarmLayout,
    me: Peer,
) -> Result<ZenohOptions, ArgsError> {
    let connect = args.connect.clone().ok_or(ArgsError::NoConnect)?;
    let listen = if listens(layout, me) {
        vec![net::listen_towards(&connect)?]
    } else {
        Vec::new()
    };
    Ok(ZenohOptions {
        connect: vec![connect],
        listen,
        config_file: args.zenoh_config.clone(),
        ..ZenohOptions::default()
    })
}
