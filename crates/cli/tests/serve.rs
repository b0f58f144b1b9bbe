//! `stereopolicy serve` keeps serving when its stdout goes away (`serve | head -1`, a log pipe
//! that closed): the banner's write fails, the server does not.
#![allow(clippy::unwrap_used)] // a failing unwrap is a failing test

mod common;

use std::io::{Read, Write};
use std::process::Command;
use std::time::{Duration, Instant};

#[test]
fn a_server_whose_stdout_is_closed_still_answers() {
    let dir = common::collected("serve-closed-stdout", 2);
    let run = dir.join("run");
    common::trained("rgb", &dir.join("data"), &run);

    // A port nobody holds, and a stdout whose reading end is already closed.
    let port = std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port();
    let (reader, writer) = std::io::pipe().unwrap();
    drop(reader);
    let mut server = Command::new(env!("CARGO_BIN_EXE_stereopolicy"))
        .args(["serve", "--port", &port.to_string(), "--checkpoint"])
        .arg(run.join("checkpoint"))
        .stdout(writer)
        .spawn()
        .unwrap();

    let deadline = Instant::now() + Duration::from_secs(120);
    let answer = loop {
        if let Some(status) = server.try_wait().unwrap() {
            panic!("the server exited ({status}) after its stdout closed");
        }
        if let Ok(mut tcp) = std::net::TcpStream::connect(("127.0.0.1", port)) {
            tcp.write_all(b"GET /healthz HTTP/1.1\r\nHost: localhost\r\n\r\n")
                .unwrap();
            tcp.set_read_timeout(Some(Duration::from_secs(10))).unwrap();
            let mut buf = [0u8; 64];
            let n = tcp.read(&mut buf).unwrap_or(0);
            break String::from_utf8_lossy(&buf[..n]).to_string();
        }
        assert!(Instant::now() < deadline, "the server never listened on {port}");
        std::thread::sleep(Duration::from_millis(100));
    };
    // Still alive once it has answered: the second line of the banner came and went.
    std::thread::sleep(Duration::from_millis(500));
    let alive = server.try_wait().unwrap().is_none();
    let _ = server.kill();
    let _ = server.wait();
    assert!(answer.starts_with("HTTP/1.1 200"), "{answer:?}");
    assert!(alive, "the server exited after answering");
    std::fs::remove_dir_all(&dir).unwrap();
}
