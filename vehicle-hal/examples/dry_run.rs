//! Dry-runs a vehicle program against the PCU emulator (or the real PCU): opens the PCU port,
//! engages, drives a gentle left arc for a few seconds, reads the encoder board if given, and
//! stops.
//!
//! ```text
//! cargo run -p vehicle-hal --features cli --bin pcu-emulator -- --link /tmp/pcu --encoder-link /tmp/enc &
//! cargo run -p vehicle-hal --features cli --example dry_run -- /tmp/pcu /tmp/enc
//! ```

use std::time::Duration;

use clap::Parser;

const LONG_ABOUT: &str = "Dry-runs a vehicle program against the PCU emulator (or the real \
PCU): opens PCU_PORT, engages, drives a gentle left arc for --seconds, reads the encoder board on \
ENCODER_PORT if given, disengages and stops. One line a second on stdout; when stdout is closed \
(`| head`) it stops driving, disengages and ends with exit code 0.

Example (with `pcu-emulator --link /tmp/pcu --encoder-link /tmp/enc` running):
  dry_run /tmp/pcu /tmp/enc --seconds 5";
use vehicle_hal::clock::{Clock, MonotonicClock};
use vehicle_hal::command::DriveCommand;
use vehicle_hal::driver::{
    EncoderBoard, EncoderBoardConfig, LinkState, PcuConfig, PcuDriver, SerialConnector,
};
use vehicle_hal::hardware::{Actuators, WheelEncoders};
use vehicle_hal::lifecycle::HardwareInterface;

/// Engages the PCU on PCU_PORT, drives a gentle left arc for SECONDS, reads the encoder board on
/// ENCODER_PORT if given, and stops.
#[derive(Parser, Debug)]
#[command(about, long_about = LONG_ABOUT)]
struct Args {
    /// The PCU's serial port (e.g. the emulator's --link path).
    pcu_port: String,
    /// The encoder board's serial port.
    encoder_port: Option<String>,
    /// How long to drive, s.
    #[arg(long, default_value_t = 3.0, value_parser = positive_seconds)]
    seconds: f64,
    /// How long to wait for the PCU's first reply, s.
    #[arg(long, default_value_t = 5.0, value_parser = positive_seconds)]
    wait: f64,
}

fn positive_seconds(s: &str) -> Result<f64, String> {
    let v: f64 = s
        .parse()
        .map_err(|e| format!("{s:?} is not a number: {e}"))?;
    if v.is_finite() && v > 0.0 && v < 1e6 {
        Ok(v)
    } else {
        Err(format!("{v} is not a duration in seconds (0 < s < 10⁶)"))
    }
}

/// Writes one line to stdout; `false` once the reader has gone (`| head` closed the pipe) or
/// stdout fails otherwise — the lines are status, so the run then ends quietly instead of
/// panicking as `println!` would.
fn say(line: std::fmt::Arguments<'_>) -> bool {
    use std::io::Write;
    let mut out = std::io::stdout().lock();
    out.write_fmt(line)
        .and_then(|()| out.write_all(b"\n"))
        .and_then(|()| out.flush())
        .is_ok()
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args = Args::parse();
    let clock = MonotonicClock::new();
    let mut pcu = PcuDriver::new(
        SerialConnector::new(&args.pcu_port),
        clock,
        PcuConfig::default(),
    )?;
    // Open the port now, so that a wrong path is reported at once and by name.
    pcu.on_configure()
        .map_err(|e| format!("cannot open the PCU port {}: {e}", args.pcu_port))?;
    let mut encoders = match &args.encoder_port {
        Some(p) => {
            let mut enc = EncoderBoard::new(
                SerialConnector::new(p),
                clock,
                EncoderBoardConfig::default(),
            );
            enc.connect().map_err(|e| {
                let why = enc
                    .last_io_error()
                    .map_or_else(|| e.to_string(), |k| k.to_string());
                format!("cannot open the encoder board port {p}: {why}")
            })?;
            Some(enc)
        }
        None => None,
    };

    // Wait for the link.
    let wait = args.wait;
    while pcu.poll() != LinkState::Up {
        if clock.now() > wait {
            return Err(format!(
                "{} is open but no PCU answered within {} s (is the emulator running, the baud rate right?)",
                args.pcu_port, wait
            )
            .into());
        }
        std::thread::sleep(Duration::from_millis(5));
    }
    // Give the CAN devices a moment to report, then engage.
    std::thread::sleep(Duration::from_millis(100));
    pcu.poll();
    pcu.engage()?;
    let start = clock.now();
    let mut next_print = start;
    while clock.now() - start < args.seconds {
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
            if !say(format_args!(
                "sent {sent:?}  status {s:?}  counts {counts:?}"
            )) {
                break; // the reader has gone: stop driving, disengage, end with exit code 0
            }
            next_print += 1.0;
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    pcu.disengage()?;
    pcu.poll();
    let _ = say(format_args!(
        "stopped; link {:?}, decoder {:?}",
        pcu.link_state(),
        pcu.decoder_stats()
    ));
    Ok(())
}
