//! `teleop netem` in process, against echo servers on loopback: bytes
//! arrive intact and in order over TCP, at least the configured delay late;
//! UDP loses about what it was told to. Only lower bounds on time are
//! asserted (the host is shared).

use std::time::{Duration, Instant};
use teleop::netem::{start, NetemArgs};
use tokio::io::{AsyncReadExt, AsyncWriteExt};
use tokio::net::{TcpListener, TcpStream, UdpSocket};

fn args(forward: String, udp: bool) -> NetemArgs {
    NetemArgs {
        udp,
        seed: 7,
        ..NetemArgs::passthrough("127.0.0.1:0", forward)
    }
}

#[tokio::test]
async fn tcp_through_the_proxy_is_intact_in_order_and_delayed() {
    let echo = TcpListener::bind("127.0.0.1:0").await.unwrap();
    let echo_addr = echo.local_addr().unwrap();
    tokio::spawn(async move {
        let (mut s, _) = echo.accept().await.unwrap();
        let mut buf = [0u8; 4096];
        loop {
            let n = s.read(&mut buf).await.unwrap();
            if n == 0 {
                break;
            }
            s.write_all(&buf[..n]).await.unwrap();
        }
    });
    let mut a = args(echo_addr.to_string(), false);
    a.delay_ms = 20.0;
    a.jitter_ms = 5.0;
    a.loss_pct = 20.0;
    let netem = start(&a).await.unwrap();
    let mut c = TcpStream::connect(netem.local_addr).await.unwrap();
    let sent: Vec<u8> = (0..50u8).collect();
    let t0 = Instant::now();
    for chunk in sent.chunks(5) {
        c.write_all(chunk).await.unwrap();
        tokio::time::sleep(Duration::from_millis(2)).await;
    }
    let mut got = vec![0u8; sent.len()];
    c.read_exact(&mut got).await.unwrap();
    // Two directions of at least 20 ms each.
    assert!(
        t0.elapsed() >= Duration::from_millis(40),
        "{:?}",
        t0.elapsed()
    );
    assert_eq!(got, sent, "bytes lost, changed or reordered");
    let s = netem.stop();
    assert!(s.forward.sent > 0 && s.backward.sent > 0, "{s:?}");
    // A lost chunk is retransmitted, never dropped from the stream.
    assert!(s.forward.lost + s.backward.lost > 0, "{s:?}");
}

#[tokio::test]
async fn udp_through_the_proxy_loses_about_what_it_was_told() {
    let echo = UdpSocket::bind("127.0.0.1:0").await.unwrap();
    let echo_addr = echo.local_addr().unwrap();
    tokio::spawn(async move {
        let mut buf = [0u8; 1500];
        loop {
            let (n, from) = echo.recv_from(&mut buf).await.unwrap();
            echo.send_to(&buf[..n], from).await.unwrap();
        }
    });
    let mut a = args(echo_addr.to_string(), true);
    a.loss_pct = 30.0;
    a.only = Some("forward".into());
    a.delay_ms = 10.0;
    let netem = start(&a).await.unwrap();
    let c = std::sync::Arc::new(UdpSocket::bind("127.0.0.1:0").await.unwrap());
    c.connect(netem.local_addr).await.unwrap();
    let n = 400u32;
    let t0 = Instant::now();
    // Receive while sending: a socket buffer left to fill would drop replies.
    let rx = c.clone();
    let counter = tokio::spawn(async move {
        let (mut received, mut first) = (0u32, None);
        let mut buf = [0u8; 16];
        while let Ok(Ok(_)) =
            tokio::time::timeout(Duration::from_millis(500), rx.recv(&mut buf)).await
        {
            first.get_or_insert_with(|| t0.elapsed());
            received += 1;
        }
        (received, first)
    });
    for k in 0..n {
        c.send(&k.to_le_bytes()).await.unwrap();
        tokio::time::sleep(Duration::from_micros(500)).await;
    }
    let (received, first) = counter.await.unwrap();
    let s = netem.stop();
    let frac = f64::from(received) / f64::from(n);
    assert!(
        (0.6..0.8).contains(&frac),
        "{received} of {n} came back ({s:?})"
    );
    // Nothing the model lost comes back (loopback itself may, rarely, drop more).
    assert!(u64::from(n - received) >= s.forward.lost, "{s:?}");
    assert!(first.unwrap() >= Duration::from_millis(10));
}

#[test]
fn out_of_range_options_are_named() {
    let mut a = args("127.0.0.1:1".into(), false);
    a.loss_pct = 99.0;
    let e = a.params("forward").unwrap_err();
    assert!(
        format!("{e:#}").contains("--loss-pct 99 is outside 0 ..= 95"),
        "{e:#}"
    );
    // In range one by one, out of range together: the burst against the loss.
    a.loss_pct = 90.0;
    a.burst = 1.05;
    let e = format!("{:#}", a.params("forward").unwrap_err());
    assert!(
        e.contains("--loss-pct 90 with --burst 1.05") && e.contains("good-to-bad"),
        "{e}"
    );
    // An option of the direction left alone is still checked.
    a.burst = 1.0;
    a.delay_ms = -1.0;
    a.only = Some("backward".into());
    let e = format!("{:#}", a.params("forward").unwrap_err());
    assert!(e.contains("--delay-ms -1 is outside 0 ..= 60000"), "{e}");
}
