//! The benchmark's result ([`ObstacleBench`]: its serialisation is the JSON, keys as
//! documented in `obstacle`) and its table.

use std::collections::BTreeMap;

use serde::Serialize;

use crate::report::Report;

/// `vnav bench obstacle --json`: every figure of the run.
#[derive(Debug, Clone, Serialize)]
pub struct ObstacleBench {
    pub approach_frames: usize,
    /// Textured obstacles per environment (Table 4.1's other axis).
    pub by_environment: BTreeMap<String, TypeFigures>,
    pub by_type: BTreeMap<String, TypeFigures>,
    /// The headline: textured obstacles first detected in the window, at the distance of
    /// the nearest part the bare body would strike (the body path).
    pub detection_rate_pct: f64,
    /// The same at the distance of the nearest part inside the safety envelope.
    pub detection_rate_pct_envelope: f64,
    /// With the low-texture boxes counted as textured.
    pub detection_rate_pct_incl_low_texture_boxes: f64,
    pub elapsed_s: f64,
    pub encounters: usize,
    /// Every failed encounter, to see why.
    pub failures: Vec<Failure>,
    pub false_alarms: usize,
    pub false_alarms_per_10min: f64,
    pub first_detection_flight_m: Quantiles,
    pub first_detection_hover_ttc_s: Quantiles,
    pub frame_ms_full_image_p50: f64,
    pub frame_ms_full_image_p99: f64,
    /// CPU time per `process` call with the ROI, one thread (ms).
    pub frame_ms_p50: f64,
    pub frame_ms_p99: f64,
    pub frame_wall_ms_full_image_p50: f64,
    pub frame_wall_ms_p50: f64,
    pub frame_wall_ms_p99: f64,
    pub image: String,
    pub low_texture_box_encounters: usize,
    pub machine: String,
    pub negative_minutes: f64,
    pub negatives: BTreeMap<String, NegativeFigures>,
    pub seed: u64,
    /// Per type, environment and scenario.
    pub table: Vec<TableRow>,
    pub textured_encounters: usize,
    pub timed_frames: usize,
}

/// One row of the table: a type in an environment and a scenario.
#[derive(Debug, Clone, Serialize)]
pub struct TableRow {
    pub accuracy_pct: f64,
    pub detected: usize,
    pub early: usize,
    pub environment: String,
    pub failed: usize,
    pub first_detection_m_p10: f64,
    pub first_detection_m_p50: f64,
    pub first_detection_m_p90: f64,
    pub first_detection_ttc_s_p50: f64,
    pub free_zone_clears: usize,
    pub free_zone_judged: usize,
    pub free_zone_passable: usize,
    pub free_zone_vertical_clears: usize,
    pub free_zone_vertical_passable: usize,
    pub scenario: String,
    pub situated: usize,
    #[serde(rename = "type")]
    pub kind: String,
    pub very_close_by_0_4m: usize,
}

/// Situated, detected (in the window), failed and their share.
#[derive(Debug, Clone, Copy, Serialize)]
pub struct TypeFigures {
    pub accuracy_pct: f64,
    pub detected: usize,
    pub failed: usize,
    pub situated: usize,
}

impl TypeFigures {
    pub fn new(situated: usize, detected: usize) -> Self {
        Self { accuracy_pct: super::score::pct(detected, situated), detected, failed: situated - detected, situated }
    }
}

/// p10 / p50 / p90 by nearest rank.
#[derive(Debug, Clone, Copy, Serialize)]
pub struct Quantiles {
    pub p10: f64,
    pub p50: f64,
    pub p90: f64,
}

/// A kind of negative segment: how many, how long, the alarm onsets in them.
#[derive(Debug, Clone, Copy, Serialize)]
pub struct NegativeFigures {
    pub alarms: usize,
    pub per_10min: f64,
    pub seconds: f64,
    pub segments: usize,
}

/// A failed encounter.
#[derive(Debug, Clone, Serialize)]
pub struct Failure {
    pub cannot_see: usize,
    pub evaluated: usize,
    pub first_body_m: Option<f64>,
    pub first_m: Option<f64>,
    pub first_ttc_s: Option<f64>,
    pub index: u64,
    pub indoor: bool,
    pub max_inverse_ttc: f64,
    pub max_scale: f64,
    pub scenario: String,
    pub speed: f64,
    #[serde(rename = "type")]
    pub kind: String,
}

impl Report for ObstacleBench {
    fn print_table(&self) {
        println!("vnav bench obstacle — {}, {}", self.machine, self.image);
        println!(
            "{:<17} {:<8} {:<7} {:>8} {:>8} {:>6} {:>6} {:>8} {:>18} {:>14} {:>14} {:>6}",
            "type", "env", "scen.", "situated", "detected", "failed", "early", "acc. %", "first det. m p10/50/90", "clears LR/UD/n", "passes LR/UD", "vc"
        );
        for r in &self.table {
            println!(
                "{:<17} {:<8} {:<7} {:>8} {:>8} {:>6} {:>6} {:>8.1} {:>6.2}/{:>5.2}/{:>5.2} {:>4}/{:>4}/{:<4} {:>6}/{:<6} {:>6}",
                r.kind,
                r.environment,
                r.scenario,
                r.situated,
                r.detected,
                r.failed,
                r.early,
                r.accuracy_pct,
                r.first_detection_m_p10,
                r.first_detection_m_p50,
                r.first_detection_m_p90,
                r.free_zone_clears,
                r.free_zone_vertical_clears,
                r.free_zone_judged,
                r.free_zone_passable,
                r.free_zone_vertical_passable,
                r.very_close_by_0_4m,
            );
        }
        println!("by type:");
        for (k, t) in &self.by_type {
            println!("  {k:<17} situated {:>4}  detected {:>4}  failed {:>4}  accuracy {:>5.1} %", t.situated, t.detected, t.failed, t.accuracy_pct);
        }
        for (k, t) in &self.by_environment {
            println!("  {:<17} situated {:>4}  detected {:>4}  failed {:>4}  accuracy {:>5.1} %  (textured)", k, t.situated, t.detected, t.failed, t.accuracy_pct);
        }
        let q = |r: &Quantiles| format!("{:.2} / {:.2} / {:.2}", r.p10, r.p50, r.p90);
        println!("first detection (textured, p10 / p50 / p90): flight {} m; hover {} s to contact", q(&self.first_detection_flight_m), q(&self.first_detection_hover_ttc_s));
        println!("negatives:");
        for (k, n) in &self.negatives {
            println!("  {k:<15} {:>4} segments {:>6.0} s  alarms {:>3}", n.segments, n.seconds, n.alarms);
        }
        println!(
            "detection rate (textured, first detection 0.5-1.2 m / hover 0.5-1.2 s to contact, nearest part the body would strike): {:.1} % of {}",
            self.detection_rate_pct, self.textured_encounters
        );
        println!(
            "  scored on the nearest part in the safety envelope (detection_rate_pct_envelope, the rates below too): {:.1} %",
            self.detection_rate_pct_envelope
        );
        println!(
            "  with the low-texture boxes counted as textured: {:.1} % of {}",
            self.detection_rate_pct_incl_low_texture_boxes,
            self.textured_encounters + self.low_texture_box_encounters
        );
        println!("false alarms: {} in {:.1} min of obstacle-free flight = {:.2} per 10 min", self.false_alarms, self.negative_minutes, self.false_alarms_per_10min);
        println!(
            "time per frame (one thread, CPU): ROI p50 {:.1} ms p99 {:.1} ms; whole image p50 {:.1} ms p99 {:.1} ms ({} frames; wall p50 {:.1} / {:.1} ms)",
            self.frame_ms_p50,
            self.frame_ms_p99,
            self.frame_ms_full_image_p50,
            self.frame_ms_full_image_p99,
            self.timed_frames,
            self.frame_wall_ms_p50,
            self.frame_wall_ms_full_image_p50,
        );
    }
}
