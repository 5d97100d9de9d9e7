//! `pcu-emulator`: the platform control unit, its CAN devices and the vehicle, simulated, on a
//! serial port or a pseudo-terminal — so the vehicle's own program can be dry-run with no
//! hardware.
//!
//! ```text
//! cargo run -p vehicle-hal --features cli --bin pcu-emulator -- --link /tmp/pcu --encoder-link /tmp/encoders
//! ```
//! then point the vehicle program's PCU port at `/tmp/pcu` and its encoder port at
//! `/tmp/encoders`.
#![forbid(unsafe_code)]

use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

use clap::Parser;

const LONG_ABOUT: &str = "Emulates the platform control unit (protocol 1 on a serial port or a \
pseudo-terminal), its CAN devices (ASM, brake driver, EPS) and the vehicle, and optionally the \
encoder board (protocol 2 on a second pseudo-terminal), so a vehicle program can be dry-run with \
no hardware. It prints the pseudo-terminals' names, then one status line a second (--quiet: none; \
when stdout is closed, e.g. by `| head`, the run ends quietly with exit code 0); --link paths are \
removed when it ends.

Example:
  pcu-emulator --link /tmp/pcu --encoder-link /tmp/enc --duration 60";
use serialport::{SerialPort, TTYPort};
use vehicle_hal::clock::{Clock, MonotonicClock, to_duration};
use vehicle_hal::driver::{CanDevices, CanDevicesConfig};
use vehicle_hal::emulator::{
    ControllerConfig, EncoderBoardEmulator, PcuEmulator, PcuEmulatorConfig,
};
use vehicle_hal::memory_can::MemoryCanBus;
use vehicle_hal::protocol::can_map::CanMap;
use vehicle_hal::sim::{
    SimulatedCanDevices, SimulatedVehicle, SimulatedVehicleConfig, VehicleParams,
};

/// Emulates the PCU (protocol 1 on a serial port or pty), the ASM, brake driver and EPS
/// (protocol 3 on an in-memory CAN bus), the vehicle, and optionally the encoder board
/// (protocol 2 on a second pty).
#[derive(Parser, Debug)]
#[command(version, about, long_about = LONG_ABOUT)]
struct Args {
    /// Serve on this serial device instead of creating a pseudo-terminal.
    #[arg(long)]
    port: Option<String>,
    /// Baud rate of --port.
    #[arg(long, default_value_t = 115_200)]
    baud: u32,
    /// Create a symbolic link at this path to the PCU's pseudo-terminal.
    #[arg(long)]
    link: Option<PathBuf>,
    /// Also emulate the encoder board on a second pseudo-terminal.
    #[arg(long)]
    encoder_pty: bool,
    /// Create a symbolic link at this path to the encoder board's pseudo-terminal
    /// (implies --encoder-pty).
    #[arg(long)]
    encoder_link: Option<PathBuf>,
    /// PCU command watchdog, ms.
    #[arg(long, default_value_t = 200)]
    watchdog_ms: u64,
    /// Seed of the simulation's noise.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Stop after this many seconds (default: run until killed).
    #[arg(long)]
    duration: Option<f64>,
    /// Print no status line.
    #[arg(long)]
    quiet: bool,
}

/// The symbolic links this run created; removed when it ends (normally, on an error, or on
/// Ctrl-C / SIGTERM, which end the main loop).
#[derive(Default)]
struct Links(Vec<PathBuf>);

impl Links {
    fn create(&mut self, path: &Option<PathBuf>, target: &str) -> Result<(), String> {
        if let Some(p) = path {
            // Replace a stale link from an earlier run, never a regular file.
            if std::fs::symlink_metadata(p).is_ok_and(|m| m.file_type().is_symlink()) {
                let _ = std::fs::remove_file(p);
            }
            std::os::unix::fs::symlink(target, p)
                .map_err(|e| format!("cannot create the link {}: {e}", p.display()))?;
            self.0.push(p.clone());
        }
        Ok(())
    }
}

impl Drop for Links {
    fn drop(&mut self) {
        for p in &self.0 {
            let _ = std::fs::remove_file(p);
        }
    }
}

fn pty(
    name: &str,
    path: &Option<PathBuf>,
    links: &mut Links,
) -> Result<(TTYPort, TTYPort), Box<dyn std::error::Error>> {
    let (mut master, slave) =
        TTYPort::pair().map_err(|e| format!("cannot create a pseudo-terminal: {e}"))?;
    master.set_timeout(Duration::from_millis(1))?;
    let slave_name = slave.name().ok_or("the pseudo-terminal has no name")?;
    links.create(path, &slave_name)?;
    // The name is also in the link; a reader that has gone already is no reason to stop.
    let _ = say(format_args!(
        "{name}: {}",
        path.as_ref()
            .map_or(slave_name.clone(), |p| p.display().to_string())
    ));
    Ok((master, slave))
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
    let running = Arc::new(AtomicBool::new(true));
    {
        let running = Arc::clone(&running);
        ctrlc::set_handler(move || running.store(false, Ordering::SeqCst))
            .map_err(|e| format!("cannot install the Ctrl-C handler: {e}"))?;
    }
    let mut links = Links::default();
    // Keep the slave ends open so the masters do not report EIO before a client connects.
    let mut keep = Vec::new();
    let port: Box<dyn SerialPort> = match &args.port {
        Some(path) => serialport::new(path, args.baud)
            .timeout(Duration::from_millis(1))
            .open()
            .map_err(|e| format!("cannot open --port {path}: {e}"))?,
        None => {
            let (master, slave) = pty("PCU port", &args.link, &mut links)?;
            keep.push(slave);
            Box::new(master)
        }
    };
    let mut encoder = if args.encoder_pty || args.encoder_link.is_some() {
        let (master, slave) = pty("encoder board port", &args.encoder_link, &mut links)?;
        keep.push(slave);
        Some(EncoderBoardEmulator::new(master))
    } else {
        None
    };

    let clock = MonotonicClock::new();
    let bus = MemoryCanBus::default();
    let devices = CanDevices::new(bus.port(), CanDevicesConfig::default())?;
    let config = PcuEmulatorConfig {
        controller: ControllerConfig {
            watchdog_timeout: Duration::from_millis(args.watchdog_ms),
            ..ControllerConfig::default()
        },
        ..PcuEmulatorConfig::default()
    };
    let mut emu = PcuEmulator::new(port, devices, clock, config);
    let mut sim_devices = SimulatedCanDevices::new(bus.port(), CanMap::default())?;
    let mut car = SimulatedVehicle::new(
        VehicleParams::default(),
        SimulatedVehicleConfig {
            seed: args.seed,
            ..SimulatedVehicleConfig::default()
        },
    )?;

    let end = args
        .duration
        .map(|d| {
            if d.is_finite() && d >= 0.0 {
                Ok(d)
            } else {
                Err(format!(
                    "--duration {d}: must be a finite number of seconds ≥ 0"
                ))
            }
        })
        .transpose()?;
    let mut next_print = 0.0;
    let mut serial_error_reported = false;
    while running.load(Ordering::SeqCst) {
        let now = clock.now();
        if end.is_some_and(|e| now >= e) {
            break;
        }
        sim_devices.poll(now, &mut car);
        match emu.poll() {
            Ok(()) => serial_error_reported = false,
            Err(e) => {
                if !serial_error_reported {
                    eprintln!("pcu-emulator: {e} (waiting for the host)");
                    serial_error_reported = true;
                }
                std::thread::sleep(Duration::from_millis(1));
            }
        }
        let sim_time = car.state().stamp;
        if now > sim_time {
            car.step(now - sim_time)?;
        }
        if let Some(board) = encoder.as_mut() {
            // The board stamps its own 5 ms ticks, however late this loop runs; its counters
            // are 32-bit and wrap, like the firmware's.
            let (l, r) = car.encoder_counts();
            let _ = board.send_due(to_duration(now), l, r);
        }
        if !args.quiet && now >= next_print {
            let s = car.state();
            let said = say(format_args!(
                "t={:7.2}s mode={:?} x={:+.3} y={:+.3} yaw={:+.3} v={:.3} delta={:+.3} brake={:.2}",
                now,
                emu.controller().mode(),
                s.x,
                s.y,
                s.yaw,
                s.speed,
                s.steering_angle,
                s.brake
            ));
            if !said {
                break; // the reader has gone: end like --duration does
            }
            next_print += 1.0;
        }
    }
    drop(keep);
    drop(links);
    Ok(())
}
