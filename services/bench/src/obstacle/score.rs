//! Scoring: an approach's outcome against Table 4.1's window, and the benchmark's figures
//! over all encounters, negatives and timed frames (see the module docs of `obstacle`).

use std::collections::BTreeMap;

use vnav_common::stats::quantile;

use super::report::{Failure, NegativeFigures, ObstacleBench, Quantiles, TableRow, TypeFigures};
use super::rays::ZoneTruth;
use super::scene::Kind;

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(super) enum Scenario {
    Flight,
    Hover,
}

impl Scenario {
    /// As in the JSON.
    pub(super) fn name(self) -> &'static str {
        match self {
            Scenario::Flight => "flight",
            Scenario::Hover => "hover",
        }
    }
}

/// The outcome of one approach.
#[derive(Debug, Clone)]
pub(super) struct Encounter {
    pub(super) index: u64,
    pub(super) kind: Kind,
    /// A box whose faces wear a low-texture photograph ([`LOW_TEXTURE_SHARE`]).
    pub(super) low_texture: bool,
    pub(super) indoor: bool,
    pub(super) scenario: Scenario,
    pub(super) speed: f64,
    /// Distance (m) and true time to contact (s) at the first detection, to the
    /// nearest part inside the controller's safety envelope (body + Eq. 5.11's
    /// 20 cm each side): what every rate but the body's is scored on.
    pub(super) first: Option<(f64, f64)>,
    /// The same to the nearest part the bare body would strike: the rate
    /// printed beside.
    pub(super) first_body: Option<(f64, f64)>,
    /// First "cannot see" or detection at ≥ 0.5 m (textureless scoring).
    pub(super) flagged_before_half_m: bool,
    pub(super) very_close_before_end: bool,
    /// Evaluated frames, of them "cannot see", while the scoring window was
    /// open (surface ≥ 0.5 m away; hover: ≥ 0.5 s to contact).
    pub(super) evaluated: usize,
    pub(super) cannot_see: usize,
    /// Largest expansion scale and its per-interval excess `(s − 1)/Δt`
    /// (1/s, the inverse time to contact) seen then: why a miss was missed.
    pub(super) max_scale: f64,
    pub(super) max_inverse_ttc: f64,
    /// The (lateral, vertical) zones of Algorithm 7 against the truth.
    pub(super) zones: Option<ZoneTruth>,
    pub(super) frames: usize,
}

impl Encounter {
    pub(super) fn textured(&self) -> bool {
        self.kind != Kind::Textureless && !self.low_texture
    }
    /// The row of the tables: the kind, low-texture boxes apart.
    pub(super) fn type_name(&self) -> &'static str {
        if self.low_texture { "box_low_texture" } else { self.kind.name() }
    }
    /// Success as a textured obstacle (the rate with the low-texture boxes
    /// counted as textured).
    pub(super) fn success_as_textured(&self) -> bool {
        in_window(self.scenario, self.first)
    }
    /// Success of a textured obstacle scored on the bare body.
    pub(super) fn success_body(&self) -> bool {
        in_window(self.scenario, self.first_body)
    }
    /// Success as in the module docs.
    pub(super) fn success(&self) -> bool {
        if !self.textured() {
            // Cannot see (the controller slows down) or an obstacle, in time.
            return self.flagged_before_half_m || self.success_as_textured();
        }
        self.success_as_textured()
    }
    pub(super) fn early(&self) -> bool {
        match (self.scenario, self.first) {
            (Scenario::Flight, Some((d, _))) => d > 1.2,
            (Scenario::Hover, Some((_, t))) => t > 1.2,
            _ => false,
        }
    }
}

/// The scoring window: first detected 0.5-1.2 m away in flight, 0.5-1.2 s to
/// contact in hover.
pub(super) fn in_window(scenario: Scenario, first: Option<(f64, f64)>) -> bool {
    match (scenario, first) {
        (Scenario::Flight, Some((d, _))) => (0.5..=1.2).contains(&d),
        (Scenario::Hover, Some((_, ttc))) => (0.5..=1.2).contains(&ttc),
        _ => false,
    }
}

pub(super) fn pct(a: usize, b: usize) -> f64 {
    if b == 0 { f64::NAN } else { 100.0 * a as f64 / b as f64 }
}

/// The per-frame times of the timing pass (ms): CPU and wall, with the ROI and the whole image.
pub(super) struct Timing {
    pub(super) cpu_roi: Vec<f64>,
    pub(super) wall_roi: Vec<f64>,
    pub(super) cpu_full: Vec<f64>,
    pub(super) wall_full: Vec<f64>,
}

/// The benchmark's figures. `enc` sorted by kind, environment and scenario; `neg` the
/// negative segments (kind, alarm onsets, seconds).
pub(super) fn figures(enc: &[Encounter], neg: &[(&'static str, usize, f64)], t: &Timing) -> ObstacleBench {
    let textured: Vec<&Encounter> = enc.iter().filter(|e| e.textured()).collect();
    // Scored on the safety envelope (every rate but the headline).
    let ok = textured.iter().filter(|e| e.success()).count();
    // The low-texture boxes counted as textured.
    let labelled: Vec<&Encounter> = enc.iter().filter(|e| e.kind != Kind::Textureless).collect();
    let ok_labelled = labelled.iter().filter(|e| e.success_as_textured()).count();
    // The headline: scored on the bare body.
    let ok_body = textured.iter().filter(|e| e.success_body()).count();
    let neg_s: f64 = neg.iter().map(|n| n.2).sum();
    let alarms: usize = neg.iter().map(|n| n.1).sum();
    let fa10 = alarms as f64 / (neg_s / 600.0);
    let mut rows = Vec::new();
    let mut by_type = BTreeMap::new();
    let names = ["person", "box", "box_low_texture", "pillar", "tree", "wall", "textureless_wall"];
    for name in names {
        let of: Vec<&Encounter> = enc.iter().filter(|e| e.type_name() == name).collect();
        if of.is_empty() {
            continue;
        }
        let det = of.iter().filter(|e| e.success()).count();
        by_type.insert(name.to_string(), TypeFigures::new(of.len(), det));
        for indoor in [true, false] {
            for sc in [Scenario::Flight, Scenario::Hover] {
                let g: Vec<&Encounter> = of.iter().copied().filter(|e| e.indoor == indoor && e.scenario == sc).collect();
                if g.is_empty() {
                    continue;
                }
                let d = g.iter().filter(|e| e.success()).count();
                let early = g.iter().filter(|e| e.early()).count();
                let firsts: Vec<f64> = g.iter().filter_map(|e| e.first.map(|f| f.0)).collect();
                let ttcs: Vec<f64> = g.iter().filter_map(|e| e.first.map(|f| f.1)).collect();
                let zones: Vec<ZoneTruth> = g.iter().filter_map(|e| e.zones).collect();
                rows.push(TableRow {
                    kind: name.to_string(),
                    environment: environment(indoor).to_string(),
                    scenario: sc.name().to_string(),
                    situated: g.len(),
                    detected: d,
                    failed: g.len() - d,
                    early,
                    accuracy_pct: pct(d, g.len()),
                    first_detection_m_p50: quantile(&firsts, 0.5),
                    first_detection_m_p10: quantile(&firsts, 0.1),
                    first_detection_m_p90: quantile(&firsts, 0.9),
                    first_detection_ttc_s_p50: quantile(&ttcs, 0.5),
                    free_zone_clears: zones.iter().filter(|z| z.clears.0).count(),
                    free_zone_vertical_clears: zones.iter().filter(|z| z.clears.1).count(),
                    free_zone_judged: zones.len(),
                    free_zone_passable: zones.iter().filter(|z| z.passable.0).count(),
                    free_zone_vertical_passable: zones.iter().filter(|z| z.passable.1).count(),
                    very_close_by_0_4m: g.iter().filter(|e| e.very_close_before_end).count(),
                });
            }
        }
    }
    // Table 4.1's other axis: per environment, over the textured obstacles.
    let mut by_env = BTreeMap::new();
    for indoor in [true, false] {
        let g: Vec<&&Encounter> = textured.iter().filter(|e| e.indoor == indoor).collect();
        let d = g.iter().filter(|e| e.success()).count();
        by_env.insert(environment(indoor).to_string(), TypeFigures::new(g.len(), d));
    }
    // Where the textured obstacles were first detected: distance in flight,
    // true time to contact in hover (the obstacle's speed is unknown there).
    let first_of = |sc: Scenario, ttc: bool| -> Vec<f64> {
        textured.iter().filter(|e| e.scenario == sc).filter_map(|e| e.first.map(|f| if ttc { f.1 } else { f.0 })).collect()
    };
    let (flight_m, hover_s) = (first_of(Scenario::Flight, false), first_of(Scenario::Hover, true));
    let q3 = |v: &[f64]| Quantiles { p10: quantile(v, 0.1), p50: quantile(v, 0.5), p90: quantile(v, 0.9) };
    let mut negatives = BTreeMap::new();
    for what in ["passing_beside", "static_hover", "sideways", "open_forward"] {
        let g: Vec<_> = neg.iter().filter(|n| n.0 == what).collect();
        let s: f64 = g.iter().map(|n| n.2).sum();
        let a: usize = g.iter().map(|n| n.1).sum();
        negatives.insert(what.to_string(), NegativeFigures { segments: g.len(), seconds: s, alarms: a, per_10min: a as f64 / (s / 600.0) });
    }
    // Every failed encounter, to see why (beyond the published figures).
    let failures = enc
        .iter()
        .filter(|e| !e.success())
        .map(|e| Failure {
            index: e.index,
            kind: e.type_name().to_string(),
            indoor: e.indoor,
            scenario: e.scenario.name().to_string(),
            speed: e.speed,
            first_m: e.first.map(|f| f.0),
            first_ttc_s: e.first.map(|f| f.1),
            first_body_m: e.first_body.map(|f| f.0),
            evaluated: e.evaluated,
            cannot_see: e.cannot_see,
            max_scale: e.max_scale,
            max_inverse_ttc: e.max_inverse_ttc,
        })
        .collect();
    ObstacleBench {
        machine: String::new(),
        encounters: enc.len(),
        textured_encounters: textured.len(),
        detection_rate_pct: pct(ok_body, textured.len()),
        low_texture_box_encounters: labelled.len() - textured.len(),
        detection_rate_pct_incl_low_texture_boxes: pct(ok_labelled, labelled.len()),
        detection_rate_pct_envelope: pct(ok, textured.len()),
        false_alarms_per_10min: fa10,
        negative_minutes: neg_s / 60.0,
        false_alarms: alarms,
        frame_ms_p50: quantile(&t.cpu_roi, 0.5),
        frame_ms_p99: quantile(&t.cpu_roi, 0.99),
        frame_wall_ms_p50: quantile(&t.wall_roi, 0.5),
        frame_wall_ms_p99: quantile(&t.wall_roi, 0.99),
        frame_ms_full_image_p50: quantile(&t.cpu_full, 0.5),
        frame_ms_full_image_p99: quantile(&t.cpu_full, 0.99),
        frame_wall_ms_full_image_p50: quantile(&t.wall_full, 0.5),
        timed_frames: t.cpu_roi.len(),
        by_type,
        by_environment: by_env,
        first_detection_flight_m: q3(&flight_m),
        first_detection_hover_ttc_s: q3(&hover_s),
        table: rows,
        negatives,
        approach_frames: enc.iter().map(|e| e.frames).sum(),
        failures,
        image: String::new(),
        seed: 0,
        elapsed_s: 0.0,
    }
}

fn environment(indoor: bool) -> &'static str {
    if indoor { "indoor" } else { "outdoor" }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn keys(v: &serde_json::Value) -> Vec<String> {
        v.as_object().unwrap().keys().cloned().collect()
    }

    /// The JSON keys are those the benchmark has always written (its `serde_json::json!`
    /// layout), in the same (sorted) order.
    #[test]
    fn the_json_keys_are_the_published_ones() {
        let e = Encounter {
            index: 3,
            kind: Kind::Person,
            low_texture: false,
            indoor: true,
            scenario: Scenario::Hover,
            speed: 1.0,
            first: None,
            first_body: None,
            flagged_before_half_m: false,
            very_close_before_end: false,
            evaluated: 10,
            cannot_see: 0,
            max_scale: 1.1,
            max_inverse_ttc: 0.2,
            zones: None,
            frames: 40,
        };
        let t = Timing { cpu_roi: vec![1.0], wall_roi: vec![1.0], cpu_full: vec![2.0], wall_full: vec![2.0] };
        let v = serde_json::to_value(figures(&[e], &[("sideways", 1, 4.0)], &t)).unwrap();
        let top = [
            "approach_frames", "by_environment", "by_type", "detection_rate_pct", "detection_rate_pct_envelope",
            "detection_rate_pct_incl_low_texture_boxes", "elapsed_s", "encounters", "failures", "false_alarms",
            "false_alarms_per_10min", "first_detection_flight_m", "first_detection_hover_ttc_s", "frame_ms_full_image_p50",
            "frame_ms_full_image_p99", "frame_ms_p50", "frame_ms_p99", "frame_wall_ms_full_image_p50", "frame_wall_ms_p50",
            "frame_wall_ms_p99", "image", "low_texture_box_encounters", "machine", "negative_minutes", "negatives", "seed",
            "table", "textured_encounters", "timed_frames",
        ];
        assert_eq!(keys(&v), top);
        assert_eq!(
            keys(&v["table"][0]),
            [
                "accuracy_pct", "detected", "early", "environment", "failed", "first_detection_m_p10", "first_detection_m_p50",
                "first_detection_m_p90", "first_detection_ttc_s_p50", "free_zone_clears", "free_zone_judged", "free_zone_passable",
                "free_zone_vertical_clears", "free_zone_vertical_passable", "scenario", "situated", "type", "very_close_by_0_4m",
            ]
        );
        assert_eq!(
            keys(&v["failures"][0]),
            ["cannot_see", "evaluated", "first_body_m", "first_m", "first_ttc_s", "index", "indoor", "max_inverse_ttc", "max_scale", "scenario", "speed", "type"]
        );
        assert_eq!(keys(&v["by_type"]["person"]), ["accuracy_pct", "detected", "failed", "situated"]);
        assert_eq!(keys(&v["by_environment"]), ["indoor", "outdoor"]);
        assert_eq!(keys(&v["first_detection_flight_m"]), ["p10", "p50", "p90"]);
        assert_eq!(keys(&v["negatives"]), ["open_forward", "passing_beside", "sideways", "static_hover"]);
        assert_eq!(keys(&v["negatives"]["sideways"]), ["alarms", "per_10min", "seconds", "segments"]);
        assert_eq!(v["table"][0]["type"], "person");
        assert_eq!(v["table"][0]["scenario"], "hover");
        assert_eq!(v["failures"][0]["first_m"], serde_json::Value::Null);
        assert_eq!(v["false_alarms"], 1);
        assert_eq!(v["by_type"]["person"]["failed"], 1);
        assert_eq!(v["detection_rate_pct"], 0.0);
        // No outdoor encounter: its rate is NaN, written as null.
        assert!(v["by_environment"]["outdoor"]["accuracy_pct"].is_null());
    }
}
