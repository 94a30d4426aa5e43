//! The baseline: a plain tokio UDP forwarder (receive a datagram, send it on), run as a child
//! process of the benchmark so it is measured exactly like the gateway.

use std::net::SocketAddr;

use tokio::net::UdpSocket;

/// Forwards every datagram received on `listen` to `to` until killed; writes the bound address
/// (`{"listen": "127.0.0.1:PORT"}`) to `ready_file` once it is serving.
pub fn run(listen: SocketAddr, to: SocketAddr, ready_file: &str) -> std::io::Result<()> {
    let runtime = tokio::runtime::Builder::new_current_thread()
        .enable_io()
        .build()?;
    runtime.block_on(async move {
        let std_socket = crate::load::bind_loopback_large_buffers_at(listen)?;
        std_socket.set_nonblocking(true)?;
        let socket = UdpSocket::from_std(std_socket)?;
        let bound = socket.local_addr()?;
        let json = format!("{{\"listen\": \"{bound}\"}}\n");
        let tmp = format!("{ready_file}.tmp");
        std::fs::write(&tmp, json)?;
        std::fs::rename(&tmp, ready_file)?;
        let mut buf = vec![0u8; 65536];
        loop {
            let (n, _from) = socket.recv_from(&mut buf).await?;
            // A send that fails (peer gone, buffer full) drops the datagram, as a router does.
            let _ = socket.send_to(&buf[..n], to).await;
        }
    })
}
