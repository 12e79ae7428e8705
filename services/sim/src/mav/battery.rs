//! The simulated flight battery (SYS_STATUS / BATTERY_STATUS).
//!
//! Current: the rotors' mechanical power is Σ τ_i ω_i = Σ c_Q ω_i³ (the drag torque c_Q ω² of
//! Appendix A times the rotor speed); the pack delivers it through a propulsion efficiency η
//! (motor × ESC), plus a constant avionics load: I = Σ c_Q ω³ / (η V) + I_avionics.
//! Charge: consumed (mAh) integrates I (1 mAh = 3.6 A·s). Voltage: the open-circuit voltage of a
//! LiPo cell at that state of charge (a standard discharge table) times the cell count, minus the
//! internal-resistance drop I R. Hovering, this gives ≈ 4.5 A for the AR.Drone preset (1000 mAh,
//! ~12 min) and ≈ 19 A for the F450 (5000 mAh, ~15 min), as the real airframes.

use crate::vehicle::Vehicle;

#[derive(Debug, Clone, PartialEq)]
pub struct BatteryConfig {
    /// Cells in series (3 = "3S").
    pub cells: u32,
    pub capacity_mah: f64,
    /// Pack internal resistance (Ω).
    pub internal_resistance_ohm: f64,
    /// Motor × ESC efficiency from electrical to shaft power.
    pub propulsion_efficiency: f64,
    /// Flight controller, radios, cameras (A).
    pub avionics_current_a: f64,
    /// State of charge at start, 0..1.
    pub initial_charge: f64,
}

impl Default for BatteryConfig {
    /// A 3S 5000 mAh LiPo (F450 class).
    fn default() -> Self {
        BatteryConfig {
            cells: 3,
            capacity_mah: 5000.0,
            internal_resistance_ohm: 0.06,
            propulsion_efficiency: 0.65,
            avionics_current_a: 0.3,
            initial_charge: 1.0,
        }
    }
}

impl BatteryConfig {
    /// The pack the preset airframe carries: the AR.Drone 2.0's 3S 1000 mAh, else 3S 5000 mAh.
    pub fn for_vehicle(v: &Vehicle) -> Self {
        if v.name.to_ascii_lowercase().contains("ardrone") {
            BatteryConfig {
                capacity_mah: 1000.0,
                internal_resistance_ohm: 0.15,
                propulsion_efficiency: 0.6,
                avionics_current_a: 0.5,
                ..BatteryConfig::default()
            }
        } else {
            BatteryConfig::default()
        }
    }
}

/// LiPo open-circuit cell voltage against state of charge (0, 0.05, 0.1, 0.2, …, 1.0).
const OCV_SOC: [f64; 12] = [0.0, 0.05, 0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8, 0.9, 1.0];
const OCV_V: [f64; 12] = [
    3.27, 3.61, 3.69, 3.73, 3.77, 3.79, 3.82, 3.87, 3.92, 3.97, 4.06, 4.2,
];

/// Open-circuit voltage of one LiPo cell at state of charge `soc` (linear between table points).
pub fn cell_ocv(soc: f64) -> f64 {
    let s = soc.clamp(0.0, 1.0);
    for i in 1..OCV_SOC.len() {
        if s <= OCV_SOC[i] {
            let t = (s - OCV_SOC[i - 1]) / (OCV_SOC[i] - OCV_SOC[i - 1]);
            return OCV_V[i - 1] + t * (OCV_V[i] - OCV_V[i - 1]);
        }
    }
    OCV_V[OCV_V.len() - 1]
}

#[derive(Debug, Clone, PartialEq)]
pub struct Battery {
    cfg: BatteryConfig,
    consumed_mah: f64,
    current_a: f64,
    voltage_v: f64,
    last_ns: Option<u64>,
}

impl Battery {
    pub fn new(cfg: BatteryConfig) -> Self {
        let mut b = Battery {
            consumed_mah: 0.0,
            current_a: 0.0,
            voltage_v: 0.0,
            last_ns: None,
            cfg,
        };
        b.voltage_v = b.open_circuit_voltage();
        b
    }

    pub fn config(&self) -> &BatteryConfig {
        &self.cfg
    }

    /// Integrate the drain up to `now_ns` with the rotor speeds `omega` (rad/s) and the rotor
    /// torque coefficient `c_q` (N·m/(rad/s)²). The first call only sets the clock.
    pub fn update(&mut self, now_ns: u64, omega: &[f64; 4], c_q: f64) {
        let v_oc = self.open_circuit_voltage();
        let shaft_w: f64 = omega.iter().map(|w| c_q * w.abs().powi(3)).sum();
        let eta = self.cfg.propulsion_efficiency.max(1e-3);
        // The terminal voltage depends on the current and vice versa: use the last voltage
        // (the loop runs at the physics rate, so the lag is one step).
        let v = self.voltage_v.max(0.5 * v_oc).max(1e-3);
        let current = shaft_w / (eta * v) + self.cfg.avionics_current_a;
        if let Some(last) = self.last_ns {
            let dt = now_ns.saturating_sub(last) as f64 * 1e-9;
            self.consumed_mah += current * dt / 3.6;
        }
        self.last_ns = Some(now_ns);
        self.current_a = current;
        self.voltage_v =
            (self.open_circuit_voltage() - current * self.cfg.internal_resistance_ohm).max(0.0);
    }

    /// State of charge 0..1.
    pub fn remaining(&self) -> f64 {
        (self.cfg.initial_charge - self.consumed_mah / self.cfg.capacity_mah).clamp(0.0, 1.0)
    }

    pub fn open_circuit_voltage(&self) -> f64 {
        self.cfg.cells as f64 * cell_ocv(self.remaining())
    }

    /// Terminal voltage under load (V).
    pub fn voltage(&self) -> f64 {
        self.voltage_v
    }

    /// Current drawn (A).
    pub fn current(&self) -> f64 {
        self.current_a
    }

    pub fn consumed_mah(&self) -> f64 {
        self.consumed_mah
    }
}
