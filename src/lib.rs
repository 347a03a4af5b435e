//! sulcus: growth-driven folding of shells (Verner & Garikipati), solved by finite elements with
//! interchangeable CPU and GPU backends. See `design.md` for the model and the contracts.

/// `eprintln!` that cannot panic: a closed or full stderr (`sulcus run … 2>&1 | head`) must
/// not stop a run, so a line that cannot be written is dropped.
#[macro_export]
macro_rules! say {
    ($($arg:tt)*) => {{
        use std::io::Write as _;
        let _ = writeln!(std::io::stderr(), $($arg)*);
    }};
}

/// `println!`/`print!` that cannot panic: `sulcus info | head -c1` ends quietly.
#[macro_export]
macro_rules! show {
    ($($arg:tt)*) => {{
        use std::io::Write as _;
        let _ = writeln!(std::io::stdout(), $($arg)*);
    }};
}

/// `print!` that cannot panic, as `show!`.
#[macro_export]
macro_rules! show_raw {
    ($($arg:tt)*) => {{
        use std::io::Write as _;
        let _ = write!(std::io::stdout(), $($arg)*);
    }};
}

pub mod backend;
pub mod bench;
pub mod case;
pub mod fem;
pub mod linalg;
pub mod mesh;
pub mod morphometrics;
pub mod output;
pub mod physics;
pub mod render;
pub mod run;
pub mod solve;
pub mod sweep;
pub mod verify;
