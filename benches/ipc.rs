//! iceoryx2 ping-pong of a [`Frame`] between two threads, each with its own node and ports (the
//! same services, QoS and WaitSet-free listener wake-up the daemon uses): one round trip = two
//! one-way frame deliveries with notify + wake-up.
//!
//! `cargo bench --bench ipc`. Service names are unique per process, so parallel runs do not
//! meet.

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Barrier};
use std::time::Duration;

use articulate::ipc::Frame;
use articulate::ipc::ports::{self, FramePublisher, Svc};
use criterion::{Criterion, criterion_group, criterion_main};
use iceoryx2::port::listener::Listener;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;

struct End {
    node: Node<Svc>,
    publisher: FramePublisher,
    subscriber: Subscriber<Svc, Frame, ()>,
    listener: Listener<Svc>,
}

impl End {
    fn new(name: &str, send: &str, recv: &str) -> End {
        let node = ports::node(name).unwrap();
        let subscriber = ports::frames_service(&node, recv)
            .unwrap()
            .subscriber_builder()
            .buffer_size(ports::FRAMES_BUFFER)
            .create()
            .unwrap();
        let listener = ports::wake_service(&node, recv)
            .unwrap()
            .listener_builder()
            .create()
            .unwrap();
        let publisher = FramePublisher::new(&node, send).unwrap();
        End {
            node,
            publisher,
            subscriber,
            listener,
        }
    }

    /// Sleeps until a frame arrives (or `stop`), returns it.
    fn recv(&self, stop: &AtomicBool) -> Option<Frame> {
        loop {
            if let Some(s) = self.subscriber.receive().unwrap() {
                return Some(*s.payload());
            }
            if stop.load(Ordering::Relaxed) {
                return None;
            }
            self.listener
                .timed_wait(|_| {}, Duration::from_millis(50))
                .unwrap();
        }
    }

    fn send(&self, f: &Frame) {
        assert!(
            self.publisher
                .send_delivered(&self.node, f, Duration::from_secs(10))
                .unwrap()
        );
    }
}

fn bench_ping_pong(c: &mut Criterion) {
    let pid = std::process::id();
    let (ping, pong) = (
        format!("articulate-bench-ipc-{pid}/ping"),
        format!("articulate-bench-ipc-{pid}/pong"),
    );
    let stop = Arc::new(AtomicBool::new(false));
    let ready = Arc::new(Barrier::new(2));
    let echo = {
        let (ping, pong, stop, ready) = (ping.clone(), pong.clone(), stop.clone(), ready.clone());
        std::thread::spawn(move || {
            let end = End::new(&format!("articulate-bench-ipc-{pid}-echo"), &pong, &ping);
            ready.wait();
            while let Some(f) = end.recv(&stop) {
                end.send(&f);
            }
        })
    };
    let end = End::new(&format!("articulate-bench-ipc-{pid}-main"), &ping, &pong);
    ready.wait();
    let frame = Frame::new(0, 0, 0, &[0.5; 16]).unwrap();
    c.bench_function("ipc_ping_pong_frame", |b| {
        b.iter(|| {
            end.send(&frame);
            end.recv(&stop).unwrap()
        });
    });
    stop.store(true, Ordering::Relaxed);
    echo.join().unwrap();
}

fn config() -> Criterion {
    Criterion::default()
        .sample_size(20)
        .warm_up_time(Duration::from_secs(1))
        .measurement_time(Duration::from_secs(3))
}

criterion_group! {
    name = benches;
    config = config();
    targets = bench_ping_pong
}
criterion_main!(benches);
