//! `sgm-predict`'s stream: observation rows in, one forecast record per frame out,
//! through [`sgm_model::Predictor`].
//!
//! ```text
//! input   CSV with a header, `time,id,x,y` (seconds) or `frame,agent,x,y` (the tracks format
//!         `sgm-data convert` reads; time = frame / fps), or JSON lines with the same keys;
//!         the format is told by the first character ('{': JSON lines)
//! frames  consecutive rows with the same time are one frame; a frame ends at the first row of
//!         a later time, at an end marker, or at the end of the input. End markers, so that a
//!         frame is answered as soon as it is complete: a blank line (CSV or JSON lines), or a
//!         whole frame as one JSON line, {"time": t, "people": [{"id", "x", "y"}, ...]}
//! ids     integers (any that fits in 64 bits) or any other text, a UUID or a name (CSV); a
//!         number or a string (JSON); each is echoed back as it came
//! output  per frame: a JSON line {"time", "people": [{"id", "times", "modes": [{"probability",
//!         "path"}]}]}, or CSV rows time,id,mode,probability,step,t,x,y; written and flushed
//!         as soon as the frame is complete
//! ```
//!
//! A row that does not parse is reported with its line number and skipped; a frame the
//! predictor refuses (out of order, a NaN, a duplicate id, a jump) is reported with the line of
//! its first row and skipped, leaving the predictor as it was; `strict` stops at the first of
//! either.

mod ids;
mod input;
mod latency;
mod output;
mod stream;

pub use ids::TrackId;
pub use latency::LatencyLog;
pub use output::OutputFormat;
pub use stream::{StreamOptions, StreamStats, run};
