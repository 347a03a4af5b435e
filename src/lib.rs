//! sulcus: growth-driven folding of shells (Verner & Garikipati), solved by finite elements with
//! interchangeable CPU and GPU backends. See `design.md` for the model and the contracts.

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
