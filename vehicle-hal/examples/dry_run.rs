//! Dry-runs a vehicle program against the PCU emulator (or the real PCU): opens the PCU port,
//! engages, drives a gentle left arc for a few seconds, reads the encoder board if given, and
//! stops.
//!
//! ```text
//! cargo run -p vehicle-hal --features cli --bin pcu-emulator -- --link /tmp/pcu --encoder-link /tmp/enc &
//! cargo run -p vehicle-hal --example dry_run -- /tmp/pcu /tmp/enc
//! ```

use std::time::Duration;

use vehicle_hal::clock::{Clock, MonotonicClock};
use vehicle_hal::command::DriveCommand;
use vehicle_hal::driver::{
    EncoderBoard, EncoderBoardConfig, LinkState, PcuConfig, PcuDriver, SerialConnector,
};
use vehicle_hal::hardware::{Actuators, WheelEncoders};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let mut args = std::env::args().skip(1);
    let pcu_path = args
        .next()
        .ok_or("usage: dry_run PCU_PORT [ENCODER_PORT] [SECONDS]")?;
    let encoder_path = args.next();
    let seconds: f64 = args.next().map_or(Ok(3.0), |s| s.parse())?;

    let clock = MonotonicClock::new();
    let mut pcu = PcuDriver::new(SerialConnector::new(pcu_path), clock, PcuConfig::default())?;
    let mut encoders = encoder_path.map(|p| {
        EncoderBoard::new(
            SerialConnector::new(p),
            clock,
            EncoderBoardConfig::default(),
        )
    });

    // Wait for the link.
    while pcu.poll() != LinkState::Up {
        if clock.now() > Duration::from_secs(5) {
            return Err("the PCU did not answer within 5 s".into());
        }
        std::thread::sleep(Duration::from_millis(5));
    }
    // Give the CAN devices a moment to report, then engage.
    std::thread::sleep(Duration::from_millis(100));
    pcu.poll();
    pcu.engage()?;
    let start = clock.now();
    let mut next_print = start;
    while clock.now() - start < Duration::from_secs_f64(seconds) {
        pcu.poll();
        let sent = pcu.drive(DriveCommand::new(0.6, 0.2, 0.0))?;
        if let Some(enc) = encoders.as_mut() {
            let _ = enc.read_counts()?;
        }
        if clock.now() >= next_print {
            let s = pcu.status();
            let counts = encoders
                .as_ref()
                .and_then(|e| e.latest())
                .map(|c| (c.left, c.right));
            println!("sent {sent:?}  status {s:?}  counts {counts:?}");
            next_print += Duration::from_secs(1);
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    pcu.disengage()?;
    pcu.poll();
    println!(
        "stopped; link {:?}, decoder {:?}",
        pcu.link_state(),
        pcu.decoder_stats()
    );
    Ok(())
}
