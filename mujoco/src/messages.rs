//! MuJoCo's own warnings and errors, made visible. By default MuJoCo prints a warning to stdout
//! (where an actor's JSON output or a progress bar hides it) and into `MUJOCO_LOG.TXT` in the
//! working directory, and on an error it waits for Enter at the console, then exits: a headless
//! actor would hang. These handlers put both on stderr, which every process of a run logs.

use std::ffi::{CStr, c_char};
use std::io::Write;
use std::sync::atomic::{AtomicU64, Ordering};

/// Warnings MuJoCo reported in this process.
static WARNINGS: AtomicU64 = AtomicU64::new(0);

/// How many warnings MuJoCo reported in this process so far (each kind of warning is reported
/// once per `Data` until its next reset, as MuJoCo does).
pub fn warnings_seen() -> u64 {
    WARNINGS.load(Ordering::Relaxed)
}

fn text_of(message: *const c_char) -> String {
    if message.is_null() {
        return "(no message)".to_owned();
    }
    // SAFETY: MuJoCo passes a NUL-terminated message that lives for the call.
    unsafe { CStr::from_ptr(message) }.to_string_lossy().into_owned()
}

/// A JSON string literal of `text` (this crate has no JSON library, and a message is plain text).
fn json_string(text: &str) -> String {
    let mut out = String::with_capacity(text.len() + 2);
    out.push('"');
    for c in text.chars() {
        match c {
            '"' => out.push_str("\\\""),
            '\\' => out.push_str("\\\\"),
            c if (c as u32) < 0x20 => out.push_str(&format!("\\u{:04x}", c as u32)),
            c => out.push(c),
        }
    }
    out.push('"');
    out
}

/// `mju_user_warning`: one JSON line on stderr; the simulation goes on as MuJoCo decided (for
/// a bad state: reset to the model's default state).
pub(crate) unsafe extern "C" fn on_warning(message: *const c_char) {
    WARNINGS.fetch_add(1, Ordering::Relaxed);
    let line = format!("{{\"event\":\"mujoco_warning\",\"message\":{}}}", json_string(&text_of(message)));
    // No panic may cross into C: a failed write to stderr is dropped.
    let _ = writeln!(std::io::stderr(), "{line}");
}

/// `mju_user_error`: MuJoCo cannot go on after an error (its state is undefined if the handler
/// returns), so the process ends with the message, as the error line a launcher reports.
pub(crate) unsafe extern "C" fn on_error(message: *const c_char) {
    let text = text_of(message);
    let _ = writeln!(std::io::stderr(), "{{\"event\":\"mujoco_error\",\"message\":{}}}", json_string(&text));
    let _ = writeln!(std::io::stderr(), "error: MuJoCo stopped this process: {text}");
    std::process::exit(1);
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn messages_become_valid_json_strings() {
        assert_eq!(
            json_string("Nan, Inf or huge value in QACC at DOF 0."),
            "\"Nan, Inf or huge value in QACC at DOF 0.\""
        );
        assert_eq!(json_string("a \"b\" \\ c\n"), "\"a \\\"b\\\" \\\\ c\\u000a\"");
    }
}
