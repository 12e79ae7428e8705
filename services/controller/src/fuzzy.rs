//! A small Mamdani engine (Sec. 5.1.2) whose rule tables are data.
//!
//! Fuzzification with Gaussian or trapezoidal membership functions (Fig. 5.3b-c),
//! rule firing strength = min over the antecedents (AND) times the rule weight,
//! min implication, max aggregation, centroid defuzzification (Eq. 5.4)
//! over a sampled output universe:
//! z_out = Σ z_i·μ(z_i) / Σ μ(z_i).
//!
//! Crisp inputs are clamped to their universe first, so the outer sets act
//! as shoulders (an error beyond the range reads as the range's end).

use serde::{Deserialize, Serialize};

/// Linguistic values of Table 5.1.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub enum Label {
    NB,
    NM,
    N,
    Z,
    P,
    PM,
    PB,
}

impl std::str::FromStr for Label {
    type Err = FuzzyError;
    fn from_str(s: &str) -> Result<Self, FuzzyError> {
        Ok(match s {
            "NB" => Label::NB,
            "NM" => Label::NM,
            "N" => Label::N,
            "Z" => Label::Z,
            "P" => Label::P,
            "PM" => Label::PM,
            "PB" => Label::PB,
            other => return Err(FuzzyError::Invalid(format!("unknown label '{other}'"))),
        })
    }
}

/// A membership function (Fig. 5.3).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(tag = "shape", rename_all = "snake_case")]
pub enum Membership {
    /// exp(-(x-mean)²/(2σ²)).
    Gaussian { mean: f64, sigma: f64 },
    /// 0 below a, rising to 1 at b, 1 to c, falling to 0 at d (a ≤ b ≤ c ≤ d;
    /// a = b or c = d gives a vertical edge, i.e. a shoulder at the universe end).
    Trapezoid { a: f64, b: f64, c: f64, d: f64 },
}

impl Membership {
    pub fn degree(&self, x: f64) -> f64 {
        match *self {
            Membership::Gaussian { mean, sigma } => (-(x - mean) * (x - mean) / (2.0 * sigma * sigma)).exp(),
            Membership::Trapezoid { a, b, c, d } => {
                if x < a || x > d {
                    0.0
                } else if x >= b && x <= c {
                    1.0
                } else if x < b {
                    (x - a) / (b - a)
                } else {
                    (d - x) / (d - c)
                }
            }
        }
    }

    fn validate(&self) -> Result<(), FuzzyError> {
        match *self {
            Membership::Gaussian { mean, sigma } if mean.is_finite() && sigma.is_finite() && sigma > 0.0 => Ok(()),
            Membership::Trapezoid { a, b, c, d }
                if [a, b, c, d].iter().all(|v| v.is_finite()) && a <= b && b <= c && c <= d && a < d =>
            {
                Ok(())
            }
            m => Err(FuzzyError::Invalid(format!("bad membership function {m:?}"))),
        }
    }
}

/// A linguistic variable: its universe and its fuzzy sets.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Variable {
    pub min: f64,
    pub max: f64,
    pub sets: Vec<(Label, Membership)>,
}

impl Variable {
    /// Gaussian sets with evenly spaced means over `[min, max]` and σ of half
    /// the spacing (neighbours cross at μ = 0.61).
    pub fn gaussians(labels: &[Label], min: f64, max: f64) -> Self {
        let n = labels.len().max(2);
        let step = (max - min) / (n - 1) as f64;
        let sets = labels
            .iter()
            .enumerate()
            .map(|(k, &l)| (l, Membership::Gaussian { mean: min + step * k as f64, sigma: step / 2.0 }))
            .collect();
        Self { min, max, sets }
    }

    /// Trapezoids centred evenly over `[min, max]`, each with a plateau of
    /// `plateau` × spacing; neighbours cross at μ = 0.5; the outer ones are
    /// shoulders.
    pub fn trapezoids(labels: &[Label], min: f64, max: f64, plateau: f64) -> Self {
        let n = labels.len().max(2);
        let step = (max - min) / (n - 1) as f64;
        let half = plateau.clamp(0.0, 0.99) * step / 2.0;
        let sets = labels
            .iter()
            .enumerate()
            .map(|(k, &l)| {
                let c = min + step * k as f64;
                let (a, b) = if k == 0 { (min, min) } else { (c - step + half, c - half) };
                let (cc, d) = if k == n - 1 { (max, max) } else { (c + half, c + step - half) };
                (l, Membership::Trapezoid { a, b, c: cc, d })
            })
            .collect();
        Self { min, max, sets }
    }

    fn validate(&self, what: &str) -> Result<(), FuzzyError> {
        if !(self.min.is_finite() && self.max.is_finite() && self.min < self.max) {
            return Err(FuzzyError::Invalid(format!("{what}: universe [{}, {}] is empty", self.min, self.max)));
        }
        if self.sets.is_empty() {
            return Err(FuzzyError::Invalid(format!("{what}: no fuzzy sets")));
        }
        for (i, (l, m)) in self.sets.iter().enumerate() {
            m.validate().map_err(|e| FuzzyError::Invalid(format!("{what} {l:?}: {e}")))?;
            if self.sets[..i].iter().any(|(o, _)| o == l) {
                return Err(FuzzyError::Invalid(format!("{what}: label {l:?} twice")));
            }
        }
        Ok(())
    }

    fn index_of(&self, l: Label) -> Option<usize> {
        self.sets.iter().position(|(o, _)| *o == l)
    }
}

/// One rule: IF input_0 is antecedent[0] AND ... THEN output is consequent.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Rule {
    pub antecedent: Vec<Label>,
    pub consequent: Label,
    /// Rule weight in [0, 1] (Sec. 5.1.2), scales the firing strength.
    #[serde(default = "one")]
    pub weight: f64,
}

fn one() -> f64 {
    1.0
}

impl Rule {
    pub fn new(antecedent: &[Label], consequent: Label) -> Self {
        Self { antecedent: antecedent.to_vec(), consequent, weight: 1.0 }
    }
}

#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum FuzzyError {
    #[error("invalid fuzzy system: {0}")]
    Invalid(String),
    #[error("expected {expected} inputs, got {got}")]
    InputCount { expected: usize, got: usize },
}

#[derive(Debug, Clone)]
struct CompiledRule {
    sets: Vec<usize>,
    out: usize,
    weight: f64,
}

/// A compiled Mamdani system: inputs, output, rules, output samples.
#[derive(Debug, Clone)]
pub struct Mamdani {
    inputs: Vec<Variable>,
    output: Variable,
    rules: Vec<CompiledRule>,
    samples: Vec<f64>,
    /// μ of each output set at each sample.
    out_mu: Vec<Vec<f64>>,
}

impl Mamdani {
    /// `samples` points over the output universe (≥ 2, ends included).
    pub fn new(inputs: Vec<Variable>, output: Variable, rules: &[Rule], samples: usize) -> Result<Self, FuzzyError> {
        if inputs.is_empty() {
            return Err(FuzzyError::Invalid("no inputs".into()));
        }
        if samples < 2 {
            return Err(FuzzyError::Invalid("need at least 2 output samples".into()));
        }
        for (i, v) in inputs.iter().enumerate() {
            v.validate(&format!("input {i}"))?;
        }
        output.validate("output")?;
        let mut compiled = Vec::with_capacity(rules.len());
        for (k, r) in rules.iter().enumerate() {
            if r.antecedent.len() != inputs.len() {
                return Err(FuzzyError::Invalid(format!("rule {k} has {} antecedents", r.antecedent.len())));
            }
            if !(0.0..=1.0).contains(&r.weight) {
                return Err(FuzzyError::Invalid(format!("rule {k} weight {} not in [0, 1]", r.weight)));
            }
            let sets = r
                .antecedent
                .iter()
                .zip(&inputs)
                .map(|(l, v)| v.index_of(*l).ok_or_else(|| FuzzyError::Invalid(format!("rule {k}: no input set {l:?}"))))
                .collect::<Result<Vec<_>, _>>()?;
            let out = output
                .index_of(r.consequent)
                .ok_or_else(|| FuzzyError::Invalid(format!("rule {k}: no output set {:?}", r.consequent)))?;
            compiled.push(CompiledRule { sets, out, weight: r.weight });
        }
        let step = (output.max - output.min) / (samples - 1) as f64;
        let zs: Vec<f64> = (0..samples).map(|i| output.min + step * i as f64).collect();
        let out_mu = output.sets.iter().map(|(_, m)| zs.iter().map(|&z| m.degree(z)).collect()).collect();
        Ok(Self { inputs, output, rules: compiled, samples: zs, out_mu })
    }

    pub fn inputs(&self) -> &[Variable] {
        &self.inputs
    }
    pub fn output(&self) -> &Variable {
        &self.output
    }

    /// Crisp output for crisp inputs. When no rule fires at all the output
    /// is the middle of the output universe (zero for the symmetric ones).
    pub fn infer(&self, x: &[f64]) -> Result<f64, FuzzyError> {
        if x.len() != self.inputs.len() {
            return Err(FuzzyError::InputCount { expected: self.inputs.len(), got: x.len() });
        }
        // Fuzzification.
        let mu_in: Vec<Vec<f64>> = self
            .inputs
            .iter()
            .zip(x)
            .map(|(v, &xi)| {
                let xi = if xi.is_nan() { 0.0f64.clamp(v.min, v.max) } else { xi.clamp(v.min, v.max) };
                v.sets.iter().map(|(_, m)| m.degree(xi)).collect()
            })
            .collect();
        // Firing strengths (min), folded per consequent by max: since
        // min(s, μ) grows with s, max over rules of min(s_r, μ_out) equals
        // min(max s_r, μ_out) for rules sharing an output set.
        let mut strength = vec![0.0f64; self.output.sets.len()];
        for r in &self.rules {
            let s = r.sets.iter().enumerate().map(|(i, &k)| mu_in[i][k]).fold(1.0, f64::min) * r.weight;
            strength[r.out] = strength[r.out].max(s);
        }
        // Min implication, max aggregation, centroid (Eq. 5.4).
        let (mut num, mut den) = (0.0, 0.0);
        for (i, &z) in self.samples.iter().enumerate() {
            let mu = strength.iter().zip(&self.out_mu).map(|(&s, m)| s.min(m[i])).fold(0.0, f64::max);
            num += z * mu;
            den += mu;
        }
        Ok(if den > 0.0 { num / den } else { 0.5 * (self.output.min + self.output.max) })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use Label::*;

    /// Triangle a..b..c as a trapezoid with b = c.
    fn tri(a: f64, b: f64, c: f64) -> Membership {
        Membership::Trapezoid { a, b, c: b, d: c }
    }

    #[test]
    fn membership_degrees() {
        let t = Membership::Trapezoid { a: 0.0, b: 1.0, c: 2.0, d: 4.0 };
        assert_eq!(t.degree(-0.1), 0.0);
        assert_eq!(t.degree(0.5), 0.5);
        assert_eq!(t.degree(1.5), 1.0);
        assert_eq!(t.degree(3.0), 0.5);
        assert_eq!(t.degree(4.1), 0.0);
        let shoulder = Membership::Trapezoid { a: -1.0, b: -1.0, c: -0.5, d: 0.0 };
        assert_eq!(shoulder.degree(-1.0), 1.0);
        let g = Membership::Gaussian { mean: 1.0, sigma: 2.0 };
        assert!((g.degree(3.0) - (-0.5f64).exp()).abs() < 1e-15);
    }

    /// One input, two rules, computed by hand below.
    #[test]
    fn mamdani_matches_hand_computation() {
        // Input: N falls 1→0 over [-1, 1], P rises 0→1 over [-1, 1].
        let input = Variable {
            min: -1.0,
            max: 1.0,
            sets: vec![
                (N, Membership::Trapezoid { a: -1.0, b: -1.0, c: -1.0, d: 1.0 }),
                (P, Membership::Trapezoid { a: -1.0, b: 1.0, c: 1.0, d: 1.0 }),
            ],
        };
        // Output: two disjoint crisp-ish blocks, L on [0,2], H on [8,10] (plateaus).
        let output = Variable {
            min: 0.0,
            max: 10.0,
            sets: vec![
                (N, Membership::Trapezoid { a: 0.0, b: 0.0, c: 2.0, d: 2.0 }),
                (P, Membership::Trapezoid { a: 8.0, b: 8.0, c: 10.0, d: 10.0 }),
            ],
        };
        let rules = [Rule::new(&[N], N), Rule::new(&[P], P)];
        let m = Mamdani::new(vec![input], output, &rules, 11).unwrap();
        // x = 0.5: μ_N = 0.25, μ_P = 0.75. Samples z = 0..10: z=0,1,2 get
        // 0.25, z = 8,9,10 get 0.75, others 0.
        // centroid = (0.25·(0+1+2) + 0.75·(8+9+10)) / (3·0.25 + 3·0.75) = 21/3 = 7.
        let z = m.infer(&[0.5]).unwrap();
        assert!((z - 7.0).abs() < 1e-12, "{z}");
        // Inputs beyond the universe clamp: x = 5 → only P fires → centroid 9.
        assert!((m.infer(&[5.0]).unwrap() - 9.0).abs() < 1e-12);
        assert!(matches!(m.infer(&[0.0, 1.0]), Err(FuzzyError::InputCount { expected: 1, got: 2 })));
    }

    #[test]
    fn two_input_min_and_triangles() {
        // Triangular output sets on [-1, 1] sampled at 0.5 steps.
        let v = || Variable {
            min: -1.0,
            max: 1.0,
            sets: vec![(N, tri(-2.0, -1.0, 1.0)), (P, tri(-1.0, 1.0, 2.0))],
        };
        let out = Variable { min: -1.0, max: 1.0, sets: vec![(N, tri(-2.0, -1.0, 0.0)), (P, tri(0.0, 1.0, 2.0))] };
        // IF a is P AND b is P THEN P; IF a is N THEN N (b any: both b sets).
        let rules = [Rule::new(&[P, P], P), Rule::new(&[N, N], N), Rule::new(&[N, P], N)];
        let m = Mamdani::new(vec![v(), v()], out, &rules, 5).unwrap();
        // a = 0.6 → μN = 0.2, μP = 0.8; b = 0 → μN = μP = 0.5.
        // P: min(0.8, 0.5) = 0.5; N: max(min(0.2,0.5), min(0.2,0.5)) = 0.2.
        // Samples z = -1, -0.5, 0, 0.5, 1: μ_outN = 1, 0.5, 0, 0, 0; μ_outP = 0, 0, 0, 0.5, 1.
        // aggregated: 0.2, 0.2, 0, 0.5, 0.5 → centroid = (-0.2 - 0.1 + 0.25 + 0.5)/1.4.
        let z = m.infer(&[0.6, 0.0]).unwrap();
        assert!((z - 0.45 / 1.4).abs() < 1e-12, "{z}");
        // Rule weight 0.5 on the P rule: P strength 0.25 → (−0.3 + 0.125 + 0.25)/(0.4+0.5).
        let mut w = rules.to_vec();
        w[0].weight = 0.5;
        let m = Mamdani::new(vec![v(), v()], m.output().clone(), &w, 5).unwrap();
        let z = m.infer(&[0.6, 0.0]).unwrap();
        assert!((z - 0.075 / 0.9).abs() < 1e-12, "{z}");
    }

    #[test]
    fn generated_sets_cross_where_documented() {
        let v = Variable::trapezoids(&[NB, N, Z, P, PB], -2.0, 2.0, 0.5);
        let mu = |l: Label, x: f64| v.sets.iter().find(|(o, _)| *o == l).unwrap().1.degree(x);
        assert_eq!(mu(Z, 0.0), 1.0);
        assert_eq!(mu(Z, 0.25), 1.0); // plateau ±0.25
        assert!((mu(Z, 0.5) - 0.5).abs() < 1e-12 && (mu(P, 0.5) - 0.5).abs() < 1e-12);
        assert_eq!(mu(PB, 2.0), 1.0);
        assert_eq!(mu(NB, -2.0), 1.0);
        let g = Variable::gaussians(&[N, Z, P], -1.0, 1.0);
        assert_eq!(g.sets[2].1, Membership::Gaussian { mean: 1.0, sigma: 0.5 });
    }

    #[test]
    fn invalid_systems_are_errors() {
        let v = Variable::gaussians(&[N, Z, P], -1.0, 1.0);
        assert!(Mamdani::new(vec![v.clone()], v.clone(), &[Rule::new(&[PB], Z)], 11).is_err());
        assert!(Mamdani::new(vec![v.clone()], v.clone(), &[Rule::new(&[N, N], Z)], 11).is_err());
        let bad = Variable { min: 1.0, max: -1.0, sets: v.sets.clone() };
        assert!(Mamdani::new(vec![bad], v.clone(), &[], 11).is_err());
        let bad_mf = Variable { min: -1.0, max: 1.0, sets: vec![(Z, Membership::Gaussian { mean: 0.0, sigma: 0.0 })] };
        assert!(Mamdani::new(vec![bad_mf], v, &[], 11).is_err());
    }
}
