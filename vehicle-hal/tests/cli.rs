//! The `pcu-emulator` binary (feature `cli`): it names the port it cannot open, and removes its
//! `--link` symlinks when it exits — at the end of `--duration` and on Ctrl-C (SIGINT).
//! Waits for the process are bounded (10 s of real time); nothing asserts on timing.
#![cfg(feature = "cli")]
// Test code: a failed unwrap or expect is a failed test.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

const WAIT: Duration = Duration::from_secs(10);

fn emulator() -> Command {
    Command::new(env!("CARGO_BIN_EXE_pcu-emulator"))
}

fn scratch(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("vehicle-hal-cli-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

fn wait_until(what: &str, mut done: impl FnMut() -> bool) {
    let start = Instant::now();
    while !done() {
        assert!(start.elapsed() < WAIT, "timed out waiting for {what}");
        std::thread::sleep(Duration::from_millis(10));
    }
}

fn wait_exit(child: &mut Child) -> std::process::ExitStatus {
    let mut status = None;
    wait_until("the emulator to exit", || {
        status = child.try_wait().unwrap();
        status.is_some()
    });
    status.unwrap()
}

fn is_link(p: &Path) -> bool {
    std::fs::symlink_metadata(p).is_ok_and(|m| m.file_type().is_symlink())
}

#[test]
fn the_links_are_removed_at_the_end_of_the_run() {
    let dir = scratch("duration");
    let (pcu, enc) = (dir.join("pcu"), dir.join("enc"));
    let mut child = emulator()
        .args(["--quiet", "--duration", "1.0", "--link"])
        .arg(&pcu)
        .arg("--encoder-link")
        .arg(&enc)
        .stdout(Stdio::null())
        .spawn()
        .unwrap();
    wait_until("the links", || is_link(&pcu) && is_link(&enc));
    assert!(std::fs::read_link(&pcu).unwrap().starts_with("/dev/pts"));
    assert!(wait_exit(&mut child).success());
    assert!(!is_link(&pcu) && !is_link(&enc));
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn the_links_are_removed_on_ctrl_c() {
    let dir = scratch("sigint");
    let pcu = dir.join("pcu");
    let mut child = emulator()
        .args(["--quiet", "--duration", "60", "--link"])
        .arg(&pcu)
        .stdout(Stdio::null())
        .spawn()
        .unwrap();
    wait_until("the link", || is_link(&pcu));
    let killed = Command::new("kill")
        .args(["-INT", &child.id().to_string()])
        .status()
        .unwrap();
    assert!(killed.success());
    assert!(wait_exit(&mut child).success());
    assert!(!is_link(&pcu));
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_port_that_cannot_be_opened_is_named() {
    let out = emulator()
        .args(["--quiet", "--port", "/nonexistent/ttyUSB9"])
        .output()
        .unwrap();
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("--port /nonexistent/ttyUSB9"), "{err}");
}

#[test]
fn a_regular_file_in_the_way_of_a_link_is_not_deleted() {
    let dir = scratch("file");
    let pcu = dir.join("pcu");
    std::fs::write(&pcu, b"keep me").unwrap();
    let out = emulator()
        .args(["--quiet", "--duration", "0.1", "--link"])
        .arg(&pcu)
        .output()
        .unwrap();
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains(&pcu.display().to_string()));
    assert_eq!(std::fs::read(&pcu).unwrap(), b"keep me");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn the_emulated_encoder_board_stamps_its_own_5_ms_ticks() {
    use std::io::Read;
    use vehicle_hal::protocol::encoder::EncoderFrame;
    use vehicle_hal::protocol::frame::FrameDecoder;
    let dir = scratch("encoder");
    let enc = dir.join("enc");
    let mut child = emulator()
        .args(["--quiet", "--duration", "60", "--encoder-link"])
        .arg(&enc)
        .stdout(Stdio::null())
        .spawn()
        .unwrap();
    wait_until("the link", || is_link(&enc));
    let mut port = serialport::new(enc.to_string_lossy(), 115_200)
        .timeout(Duration::from_millis(5))
        .open()
        .unwrap();
    let mut decoder = FrameDecoder::new();
    let mut frames = Vec::new();
    let mut buf = [0u8; 512];
    wait_until("100 encoder frames", || {
        if let Ok(n) = port.read(&mut buf) {
            decoder.decode(&buf[..n], |f| {
                frames.push(EncoderFrame::decode(&f).unwrap())
            });
        }
        frames.len() >= 100
    });
    let _ = child.kill();
    let _ = child.wait();
    // Every frame on the grid, however the emulator's loop was scheduled; frames lost (if the
    // machine stalled) advance the sequence number with the time.
    for f in &frames {
        assert_eq!(f.board_time_us % 5000, 0, "{f:?}");
    }
    for w in frames.windows(2) {
        let periods = w[1].board_time_us.wrapping_sub(w[0].board_time_us) / 5000;
        assert!(periods >= 1, "{w:?}");
        assert_eq!(w[1].seq, w[0].seq.wrapping_add(periods as u8), "{w:?}");
    }
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_reader_that_stops_after_one_line_ends_the_run_quietly_with_success() {
    // `pcu-emulator | head -1`: read one line, close the pipe; the next status line ends the
    // run (long before --duration) with exit code 0, no panic, and the link removed.
    let dir = scratch("head");
    let pcu = dir.join("pcu");
    let mut child = emulator()
        .args(["--duration", "30", "--link"])
        .arg(&pcu)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let mut stdout = std::io::BufReader::new(child.stdout.take().unwrap());
    let mut first = String::new();
    std::io::BufRead::read_line(&mut stdout, &mut first).unwrap();
    assert!(first.starts_with("PCU port: "), "{first}");
    drop(stdout);
    let status = wait_exit(&mut child);
    let mut stderr = String::new();
    std::io::Read::read_to_string(&mut child.stderr.take().unwrap(), &mut stderr).unwrap();
    assert!(status.success(), "{status:?}: {stderr}");
    assert!(!stderr.contains("panicked"), "{stderr}");
    assert!(!is_link(&pcu));
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn help_says_what_the_tool_does() {
    let out = emulator().arg("--help").output().unwrap();
    let help = String::from_utf8(out.stdout).unwrap();
    assert!(
        help.contains("Emulates the platform control unit"),
        "{help}"
    );
    assert!(help.contains("Example:"), "{help}");
}
