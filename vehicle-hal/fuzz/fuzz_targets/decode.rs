//! Any byte sequence through every parser and the PCU's state machine: nothing may panic, and
//! every frame the decoder returns must be present, intact, in the input.
#![no_main]

use std::time::Duration;

use libfuzzer_sys::fuzz_target;
use vehicle_hal::emulator::{ControllerConfig, PcuController};
use vehicle_hal::protocol::can_map::{CanMap, CanMessage};
use vehicle_hal::protocol::encoder::EncoderFrame;
use vehicle_hal::protocol::frame::{FrameDecoder, MAX_FRAME};
use vehicle_hal::protocol::pcu::{HostMessage, PcuMessage};

fuzz_target!(|data: &[u8]| {
    let mut decoder = FrameDecoder::new();
    let mut controller = PcuController::new(ControllerConfig::default());
    let mut t = Duration::ZERO;
    // Feed in two chunks split at the first byte's value, to exercise partial frames.
    let split = data
        .first()
        .map_or(0, |&b| usize::from(b) % (data.len() + 1));
    for chunk in [&data[..split], &data[split..]] {
        decoder.decode(chunk, |frame| {
            let mut buf = [0u8; MAX_FRAME];
            let n = frame.encode(&mut buf).expect("a decoded frame re-encodes");
            assert!(
                data.windows(n).any(|w| w == &buf[..n]),
                "frame not in the input"
            );
            if let Ok(m) = HostMessage::decode(&frame) {
                t += Duration::from_millis(7);
                let _ = controller.handle(&m, t);
                let _ = controller.tick(t);
            }
            let _ = PcuMessage::decode(&frame);
            let _ = EncoderFrame::decode(&frame);
        });
    }
    let map = CanMap::default();
    for (i, m) in CanMessage::ALL.into_iter().enumerate() {
        let start = i.min(data.len());
        let _ = map.decode(m, &data[start..data.len().min(start + 8)]);
    }
});
