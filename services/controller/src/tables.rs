//! The seed's rule tables (Tables 5.2-5.7) as data, the membership ranges
//! (lost with the seed's figures 5.5, 5.7, 5.9, 5.11: chosen here) and the
//! six compiled Mamdani systems.
//!
//! Reading of the tables (the row-header text is garbled in the seed's text
//! layer: it is the rotated axis title, rendered as "0 2 E 「", "© E E - %",
//! "क 2 ẏ", "ミ E , - خ"):
//! - rows are the velocity input (Table 5.5 keeps "ẏ" of the "ẏ velocity"
//!   title; the text says each angle output has two inputs, "horizontal
//!   velocity and its corresponding angle"), columns the angle input under
//!   the "Pitch/Roll Angle (deg)" title, both ordered NB, N, Z, P, PB;
//! - in Tables 5.6-5.7 the three column blocks are ΔX (ΔY) < 0, = 0, > 0, the
//!   distance input with three sets N, Z, P.
//! - Table 5.8's last two rows are shifted in the text layer ("Upward yaw = 0
//!   throttle = 0 / Downward throttle + throttle - U"); read as Hover:
//!   pitch = roll = 0 (and yaw = throttle = 0), Upward: throttle + (U),
//!   Downward: throttle − (D).
//!
//! Units: the seed labels altitude in mm and angles in degrees; everything
//! here is SI (m, rad, m/s, rad/s).
//!
//! Chosen ranges (defaults of [`FuzzyConfig`], tuned on the linearised
//! attitude → acceleration plant of the tests, 0.15 s attitude lag):
//! - altitude error ±1.0 m → climb rate ±1.0 m/s, 7 Gaussians each;
//! - yaw error ±0.8 rad → yaw rate ±1.2 rad/s, 5 Gaussians each;
//! - attitude angle input ±0.35 rad (20°), velocity ±2 m/s, command output
//!   ±0.30 rad, 5 trapezoids each (plateau half the spacing);
//! - distance ±3 m with N / Z / P: Z a triangle over ±1.5 m, N and P
//!   shoulders from 0 to ∓1.5 m.
//!
//! Checked in the full simulator (vnav-sim: Appendix A physics, Fig. 5.21
//! autopilot, AR.Drone-like airframe, lock-step, true pose; `vnav bench
//! control`): with these values the fuzzy controller lands 4-6 cm from the
//! last waypoint (xy) and holds z within 0.1 mm before the descent on the
//! diamond, square, rectangle and square-wave missions, cruising at
//! ~0.6-0.7 m/s (PID: ~1 m/s, its speed limit). The same values are written
//! out in deploy/config/controller.toml.
//!
//! Sign conventions the tables imply and that match NED/FRD: pitch − =
//! forward (Table 5.8), roll + = slide right; ΔX > 0 is a waypoint ahead,
//! ΔY > 0 one to the right.

use serde::{Deserialize, Serialize};

use crate::fuzzy::{FuzzyError, Label, Label::*, Mamdani, Membership, Rule, Variable};

/// The 7 sets of the altitude controller (Table 5.2).
pub const ALTITUDE_SETS: [Label; 7] = [NB, NM, N, Z, P, PM, PB];
/// Table 5.2: altitude error set → altitude output set.
pub const ALTITUDE_TABLE: [(Label, Label); 7] = [(NB, NB), (NM, NM), (N, N), (Z, Z), (P, P), (PM, PM), (PB, PB)];
/// The 5 sets of yaw, angles and velocities.
pub const FIVE_SETS: [Label; 5] = [NB, N, Z, P, PB];
/// Table 5.3: yaw error set → yaw output set.
pub const YAW_TABLE: [(Label, Label); 5] = [(NB, NB), (N, N), (Z, Z), (P, P), (PB, PB)];
/// Distance sets of the position mode: ΔX < 0, ΔX = 0, ΔX > 0.
pub const DISTANCE_SETS: [Label; 3] = [N, Z, P];

/// Table 5.4 (stability pitch): `[velocity][angle]`, both NB, N, Z, P, PB.
pub const STABILITY_PITCH: [[Label; 5]; 5] = [
    [Z, Z, NB, NB, NB],
    [Z, Z, N, N, NB],
    [P, P, Z, N, N],
    [PB, P, P, Z, Z],
    [PB, PB, PB, Z, Z],
];

/// Table 5.5 (stability roll): `[velocity][angle]`.
pub const STABILITY_ROLL: [[Label; 5]; 5] = [
    [PB, PB, PB, Z, Z],
    [PB, P, P, Z, Z],
    [P, P, Z, N, N],
    [Z, Z, N, N, NB],
    [Z, Z, NB, NB, NB],
];

/// Table 5.6 (position pitch): `[distance: ΔX<0, =0, >0][velocity][angle]`.
pub const POSITION_PITCH: [[[Label; 5]; 5]; 3] = [
    [[Z, Z, N, N, NB], [P, P, Z, N, N], [P, P, P, Z, N], [PB, PB, P, Z, N], [PB, PB, PB, Z, Z]],
    [[Z, Z, NB, NB, NB], [P, Z, N, NB, NB], [PB, P, Z, N, NB], [PB, PB, P, Z, N], [PB, PB, PB, Z, Z]],
    [[Z, Z, NB, NB, NB], [P, Z, NB, NB, NB], [P, Z, N, N, N], [P, P, Z, N, N], [PB, P, P, Z, Z]],
];

/// Table 5.7 (position roll): `[distance: ΔY<0, =0, >0][velocity][angle]`.
pub const POSITION_ROLL: [[[Label; 5]; 5]; 3] = [
    [[PB, P, P, Z, Z], [P, P, Z, N, N], [P, Z, N, N, N], [P, Z, N, NB, NB], [Z, Z, NB, NB, NB]],
    [[PB, PB, PB, Z, Z], [PB, PB, P, Z, N], [PB, P, Z, N, NB], [Z, Z, N, NB, NB], [P, Z, NB, NB, NB]],
    [[PB, PB, PB, Z, Z], [PB, PB, P, Z, N], [P, P, P, Z, N], [P, P, Z, N, N], [Z, Z, N, N, NB]],
];

/// One-input rules of Tables 5.2 / 5.3.
pub fn single_input_rules(table: &[(Label, Label)]) -> Vec<Rule> {
    table.iter().map(|&(i, o)| Rule::new(&[i], o)).collect()
}

/// 25 rules, antecedent order (angle, velocity).
pub fn stability_rules(table: &[[Label; 5]; 5]) -> Vec<Rule> {
    let mut out = Vec::with_capacity(25);
    for (vi, row) in table.iter().enumerate() {
        for (ai, &o) in row.iter().enumerate() {
            out.push(Rule::new(&[FIVE_SETS[ai], FIVE_SETS[vi]], o));
        }
    }
    out
}

/// 75 rules, antecedent order (angle, velocity, distance).
pub fn position_rules(table: &[[[Label; 5]; 5]; 3]) -> Vec<Rule> {
    let mut out = Vec::with_capacity(75);
    for (di, block) in table.iter().enumerate() {
        for (vi, row) in block.iter().enumerate() {
            for (ai, &o) in row.iter().enumerate() {
                out.push(Rule::new(&[FIVE_SETS[ai], FIVE_SETS[vi], DISTANCE_SETS[di]], o));
            }
        }
    }
    out
}

/// Membership ranges of every variable (serde: loadable from TOML).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct FuzzyConfig {
    /// Output-universe samples for the centroid (Eq. 5.4).
    pub samples: usize,
    /// Altitude error (m, Eq. 5.5) → climb rate (m/s): Table 5.2.
    pub altitude_error: Variable,
    pub climb_rate: Variable,
    /// Yaw error (rad, Eq. 5.5) → yaw rate (rad/s): Table 5.3.
    pub yaw_error: Variable,
    pub yaw_rate: Variable,
    /// Pitch/roll angle input (rad), both modes.
    pub angle: Variable,
    /// Horizontal velocity input (m/s, heading frame), both modes.
    pub velocity: Variable,
    /// Distance to the hover point / waypoint (m, heading frame): position mode.
    pub distance: Variable,
    /// Pitch/roll command output (rad).
    pub attitude_command: Variable,
}

impl Default for FuzzyConfig {
    fn default() -> Self {
        Self {
            samples: 201,
            altitude_error: Variable::gaussians(&ALTITUDE_SETS, -1.0, 1.0),
            climb_rate: Variable::gaussians(&ALTITUDE_SETS, -1.0, 1.0),
            yaw_error: Variable::gaussians(&FIVE_SETS, -0.8, 0.8),
            yaw_rate: Variable::gaussians(&FIVE_SETS, -1.2, 1.2),
            angle: Variable::trapezoids(&FIVE_SETS, -0.35, 0.35, 0.5),
            velocity: Variable::trapezoids(&FIVE_SETS, -2.0, 2.0, 0.5),
            distance: Variable {
                min: -3.0,
                max: 3.0,
                sets: vec![
                    (N, Membership::Trapezoid { a: -3.0, b: -3.0, c: -1.5, d: 0.0 }),
                    (Z, Membership::Trapezoid { a: -1.5, b: 0.0, c: 0.0, d: 1.5 }),
                    (P, Membership::Trapezoid { a: 0.0, b: 1.5, c: 3.0, d: 3.0 }),
                ],
            },
            attitude_command: Variable::trapezoids(&FIVE_SETS, -0.30, 0.30, 0.5),
        }
    }
}

/// The six compiled fuzzy controllers of Fig. 5.4.
#[derive(Debug, Clone)]
pub struct FuzzySystems {
    pub altitude: Mamdani,
    pub yaw: Mamdani,
    pub stability_pitch: Mamdani,
    pub stability_roll: Mamdani,
    pub position_pitch: Mamdani,
    pub position_roll: Mamdani,
}

impl FuzzySystems {
    pub fn new(c: &FuzzyConfig) -> Result<Self, FuzzyError> {
        let n = c.samples;
        let stab = |t| Mamdani::new(vec![c.angle.clone(), c.velocity.clone()], c.attitude_command.clone(), &stability_rules(t), n);
        let pos = |t| {
            Mamdani::new(
                vec![c.angle.clone(), c.velocity.clone(), c.distance.clone()],
                c.attitude_command.clone(),
                &position_rules(t),
                n,
            )
        };
        Ok(Self {
            altitude: Mamdani::new(vec![c.altitude_error.clone()], c.climb_rate.clone(), &single_input_rules(&ALTITUDE_TABLE), n)?,
            yaw: Mamdani::new(vec![c.yaw_error.clone()], c.yaw_rate.clone(), &single_input_rules(&YAW_TABLE), n)?,
            stability_pitch: stab(&STABILITY_PITCH)?,
            stability_roll: stab(&STABILITY_ROLL)?,
            position_pitch: pos(&POSITION_PITCH)?,
            position_roll: pos(&POSITION_ROLL)?,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The seed's tables as printed (rows: velocity NB..PB, columns: angle
    /// NB..PB; position tables: the ΔX<0 | ΔX=0 | ΔX>0 blocks side by side).
    const SEED_5_4: &str = "
        NB | Z Z NB NB NB
        N  | Z Z N N NB
        Z  | P P Z N N
        P  | PB P P Z Z
        PB | PB PB PB Z Z";
    const SEED_5_5: &str = "
        NB | PB PB PB Z Z
        N  | PB P P Z Z
        Z  | P P Z N N
        P  | Z Z N N NB
        PB | Z Z NB NB NB";
    const SEED_5_6: &str = "
        NB | Z Z N N NB    Z Z NB NB NB   Z Z NB NB NB
        N  | P P Z N N     P Z N NB NB    P Z NB NB NB
        Z  | P P P Z N     PB P Z N NB    P Z N N N
        P  | PB PB P Z N   PB PB P Z N    P P Z N N
        PB | PB PB PB Z Z  PB PB PB Z Z   PB P P Z Z";
    const SEED_5_7: &str = "
        NB | PB P P Z Z    PB PB PB Z Z   PB PB PB Z Z
        N  | P P Z N N     PB PB P Z N    PB PB P Z N
        Z  | P Z N N N     PB P Z N NB    P P P Z N
        P  | P Z N NB NB   Z Z N NB NB    P P Z N N
        PB | Z Z NB NB NB  P Z NB NB NB   Z Z N N NB";

    /// (velocity label, cells in print order).
    fn parse(t: &str) -> Vec<(Label, Vec<Label>)> {
        t.lines()
            .filter(|l| l.contains('|'))
            .map(|l| {
                let (h, cells) = l.split_once('|').unwrap();
                (h.trim().parse().unwrap(), cells.split_whitespace().map(|c| c.parse().unwrap()).collect())
            })
            .collect()
    }

    fn lookup(rules: &[Rule], ante: &[Label]) -> Label {
        let hits: Vec<_> = rules.iter().filter(|r| r.antecedent == ante).collect();
        assert_eq!(hits.len(), 1, "exactly one rule for {ante:?}");
        hits[0].consequent
    }

    #[test]
    fn stability_tables_match_the_seed_cell_by_cell() {
        for (seed, table) in [(SEED_5_4, &STABILITY_PITCH), (SEED_5_5, &STABILITY_ROLL)] {
            let rules = stability_rules(table);
            assert_eq!(rules.len(), 25);
            let rows = parse(seed);
            assert_eq!(rows.len(), 5);
            for (vel, cells) in rows {
                assert_eq!(cells.len(), 5);
                for (ai, &want) in cells.iter().enumerate() {
                    assert_eq!(lookup(&rules, &[FIVE_SETS[ai], vel]), want, "angle {:?} vel {vel:?}", FIVE_SETS[ai]);
                }
            }
        }
    }

    #[test]
    fn position_tables_match_the_seed_cell_by_cell() {
        for (seed, table) in [(SEED_5_6, &POSITION_PITCH), (SEED_5_7, &POSITION_ROLL)] {
            let rules = position_rules(table);
            assert_eq!(rules.len(), 75);
            for (vel, cells) in parse(seed) {
                assert_eq!(cells.len(), 15);
                for (k, &want) in cells.iter().enumerate() {
                    let (di, ai) = (k / 5, k % 5);
                    let ante = [FIVE_SETS[ai], vel, DISTANCE_SETS[di]];
                    assert_eq!(lookup(&rules, &ante), want, "{ante:?}");
                }
            }
        }
    }

    #[test]
    fn altitude_and_yaw_tables_are_the_identity_of_the_seed() {
        let alt = single_input_rules(&ALTITUDE_TABLE);
        assert_eq!(alt.len(), 7);
        for (r, l) in alt.iter().zip(["NB", "NM", "N", "Z", "P", "PM", "PB"]) {
            let l: Label = l.parse().unwrap();
            assert_eq!((r.antecedent.as_slice(), r.consequent), ([l].as_slice(), l));
        }
        let yaw = single_input_rules(&YAW_TABLE);
        assert_eq!(yaw.len(), 5);
        assert!(yaw.iter().zip(FIVE_SETS).all(|(r, l)| r.antecedent == [l] && r.consequent == l));
    }

    #[test]
    fn default_systems_behave_as_the_tables_say() {
        let s = FuzzySystems::new(&FuzzyConfig::default()).unwrap();
        // At rest on the waypoint: no command (centre cell Z of every table).
        assert!(s.position_pitch.infer(&[0.0, 0.0, 0.0]).unwrap().abs() < 1e-12);
        assert!(s.position_roll.infer(&[0.0, 0.0, 0.0]).unwrap().abs() < 1e-12);
        assert!(s.altitude.infer(&[0.0]).unwrap().abs() < 1e-12);
        // Waypoint ahead → pitch forward (negative); to the right → roll positive.
        assert!(s.position_pitch.infer(&[0.0, 0.0, 2.0]).unwrap() < -0.05);
        assert!(s.position_roll.infer(&[0.0, 0.0, 2.0]).unwrap() > 0.05);
        // Moving forward with nothing ahead → brake (pitch up), Table 5.4 row P.
        assert!(s.stability_pitch.infer(&[0.0, 1.0]).unwrap() > 0.05);
        // Moving right → roll left to brake, Table 5.5 row P.
        assert!(s.stability_roll.infer(&[0.0, 1.0]).unwrap() < -0.05);
        // Below the reference → climb; yaw error + → turn right.
        assert!(s.altitude.infer(&[0.5]).unwrap() > 0.2);
        assert!(s.yaw.infer(&[0.4]).unwrap() > 0.2);
    }

    #[test]
    fn config_loads_from_toml() {
        let c = FuzzyConfig::default();
        let text = toml::to_string(&c).unwrap();
        let back: FuzzyConfig = toml::from_str(&text).unwrap();
        assert_eq!(back, c);
        // A partial file keeps the defaults for the rest.
        let partial: FuzzyConfig = toml::from_str("samples = 101\n").unwrap();
        assert_eq!(partial.samples, 101);
        assert_eq!(partial.angle, c.angle);
        let custom: FuzzyConfig = toml::from_str(
            "[yaw_error]\nmin = -1.0\nmax = 1.0\nsets = [[\"N\", { shape = \"gaussian\", mean = -1.0, sigma = 0.5 }], [\"Z\", { shape = \"trapezoid\", a = -0.5, b = 0.0, c = 0.0, d = 0.5 }]]\n",
        )
        .unwrap();
        assert_eq!(custom.yaw_error.sets[1].1, Membership::Trapezoid { a: -0.5, b: 0.0, c: 0.0, d: 0.5 });
    }
}
