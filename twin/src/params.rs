//! Physical parameters of one fish. Table 1 of the paper plus every assumption the
//! paper leaves open, each named and defaulted (see twin/README.md for the why).
//!
//! Two presets:
//! - [`FishParams::default`] / [`FishParams::calibrated`]: the twin's default. Su
//!   (2009) spring constants, joint torques with lever arms from the deformed
//!   chain, the dynamic tail, and drag coefficients calibrated so the twin swims
//!   2.15 BL/s at 3 Hz, 60 deg as the prototype did.
//! - [`FishParams::paper`]: the paper's own simulation (Section III): eq. (12)
//!   springs, quasi-static eq. (10) with undeformed lever arms, eq. (16)-(17)
//!   velocities and a slope of tan(Phi) along the tail for the load of eq. (6).
//!
//! Every struct is `#[serde(default)]`, so a TOML or JSON file only names what it
//! changes; unknown fields are refused so a typo is an error, not a silent default.

use serde::{Deserialize, Serialize};

/// The wire-driven active body (Fig. 1-2, Table 1).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "schemas", derive(schemars::JsonSchema))]
#[serde(deny_unknown_fields, default)]
pub struct ActiveBodyParams {
    /// N: number of vertebrae, and so of joints (paper: 5).
    pub vertebrae: u32,
    /// H: length of one vertebra (Table 1: 8.4 mm).
    pub vertebra_length_m: f64,
    /// h0: gap between two vertebrae (Table 1: 7 mm).
    pub gap_m: f64,
    /// d: distance between the two driving wires (Table 1: 24 mm).
    pub wire_spacing_m: f64,
    /// r: radius of the reel on the servo horn. Not in the paper; Fig. 7 shows
    /// alpha ~ Phi/2, which eq. (4) gives with r = 24 mm (= d).
    pub reel_radius_m: f64,
}

impl Default for ActiveBodyParams {
    fn default() -> Self {
        Self {
            vertebrae: 5,
            vertebra_length_m: 0.0084,
            gap_m: 0.007,
            wire_spacing_m: 0.024,
            reel_radius_m: 0.024,
        }
    }
}

impl ActiveBodyParams {
    /// L_a = N (H + h0): 77 mm for the prototype.
    pub fn length_m(&self) -> f64 {
        f64::from(self.vertebrae) * (self.vertebra_length_m + self.gap_m)
    }
}

/// The whole fish: lengths, masses, cross-sections (Section IV.A).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "schemas", derive(schemars::JsonSchema))]
#[serde(deny_unknown_fields, default)]
pub struct BodyParams {
    /// Body length BL (Section IV.A: 310 mm). Speeds in BL/s divide by this.
    pub body_length_m: f64,
    /// Total mass (Section IV.A: "nearly 0.5 kg").
    pub mass_kg: f64,
    /// Mass of the five vertebrae, wires and skin. Assumed: 3D-printed vertebrae
    /// of ~10 g each plus skin.
    pub active_body_mass_kg: f64,
    /// Depth (dorsal-ventral height) of the head at the active body. Assumed from
    /// the photographs of Fig. 10: ~60 mm.
    pub head_height_m: f64,
    /// Width of the head. Assumed ~40 mm; only the frontal area uses it.
    pub head_width_m: f64,
    /// Depth of the active body (vertebrae and skin). Assumed ~50 mm.
    pub active_body_height_m: f64,
}

impl Default for BodyParams {
    fn default() -> Self {
        Self {
            body_length_m: 0.310,
            mass_kg: 0.5,
            active_body_mass_kg: 0.05,
            head_height_m: 0.06,
            head_width_m: 0.04,
            active_body_height_m: 0.05,
        }
    }
}

/// The cast silicone compliant tail (Fig. 3-5, Table 1) and its 3R PRBM.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "schemas", derive(schemars::JsonSchema))]
#[serde(deny_unknown_fields, default)]
pub struct TailParams {
    /// L_c (Section IV.A: 110 mm).
    pub length_m: f64,
    /// E of the silicone (Table 1: 80 kPa).
    pub youngs_modulus_pa: f64,
    /// Density of the silicone (Table 1: 1080 kg/m^3).
    pub density_kg_m3: f64,
    /// Characteristic radius factors gamma_0..gamma_3 (Section III and Su 2009:
    /// 0.10, 0.35, 0.40, 0.15; they sum to 1).
    pub gamma: [f64; 4],
    /// S_c at the tail base (x = 0). The paper gives no profile; assumed from
    /// Fig. 10(c): the tail narrows to a peduncle and widens into the caudal fin.
    pub base_height_m: f64,
    /// S_c at the peduncle.
    pub peduncle_height_m: f64,
    /// Where the peduncle is, as a fraction of L_c.
    pub peduncle_position: f64,
    /// S_c at the trailing edge (the caudal fin's span).
    pub tip_height_m: f64,
    /// Thickness at the base; linear taper to `tip_thickness_m`. Sets EI with an
    /// elliptic section, I = pi S t^3 / 64. Calibrated (see README).
    pub base_thickness_m: f64,
    /// Thickness at the trailing edge.
    pub tip_thickness_m: f64,
    /// Strips per PRBM link used to integrate the distributed load of eq. (6).
    pub strips_per_link: u32,
}

impl Default for TailParams {
    fn default() -> Self {
        Self {
            length_m: 0.110,
            youngs_modulus_pa: 80e3,
            density_kg_m3: 1080.0,
            gamma: [0.10, 0.35, 0.40, 0.15],
            base_height_m: 0.050,
            peduncle_height_m: 0.025,
            peduncle_position: 0.55,
            tip_height_m: 0.065,
            base_thickness_m: 0.068,
            tip_thickness_m: 0.034,
            strips_per_link: 3,
        }
    }
}

impl TailParams {
    /// S_c(x): tail height at `x_m` from the base (piecewise linear).
    pub fn height_m(&self, x_m: f64) -> f64 {
        let xp = self.peduncle_position * self.length_m;
        if x_m <= xp {
            let f = (x_m / xp).clamp(0.0, 1.0);
            self.base_height_m + (self.peduncle_height_m - self.base_height_m) * f
        } else {
            let f = ((x_m - xp) / (self.length_m - xp)).clamp(0.0, 1.0);
            self.peduncle_height_m + (self.tip_height_m - self.peduncle_height_m) * f
        }
    }

    /// Tail thickness at `x_m` from the base (linear taper).
    pub fn thickness_m(&self, x_m: f64) -> f64 {
        let f = (x_m / self.length_m).clamp(0.0, 1.0);
        self.base_thickness_m + (self.tip_thickness_m - self.base_thickness_m) * f
    }

    /// Second moment of area of the elliptic section at `x_m`: pi S t^3 / 64.
    pub fn second_moment_m4(&self, x_m: f64) -> f64 {
        let t = self.thickness_m(x_m);
        std::f64::consts::PI * self.height_m(x_m) * t * t * t / 64.0
    }

    /// Bending stiffness EI at `x_m`.
    pub fn ei_n_m2(&self, x_m: f64) -> f64 {
        self.youngs_modulus_pa * self.second_moment_m4(x_m)
    }

    /// Structural mass per unit length at `x_m` (elliptic section).
    pub fn mass_per_length_kg_m(&self, x_m: f64) -> f64 {
        self.density_kg_m3
            * std::f64::consts::FRAC_PI_4
            * self.height_m(x_m)
            * self.thickness_m(x_m)
    }

    /// Arc length from the tail base to joint `j` (1..=3), at the start of link j.
    pub fn joint_position_m(&self, j: usize) -> f64 {
        self.gamma[..j].iter().sum::<f64>() * self.length_m
    }

    /// Mass of the tail (integrated numerically).
    pub fn mass_kg(&self) -> f64 {
        let n = 200;
        let dx = self.length_m / n as f64;
        (0..n)
            .map(|i| self.mass_per_length_kg_m((i as f64 + 0.5) * dx) * dx)
            .sum()
    }
}

/// The servo (KST DS1509MG) as the twin sees it: a first-order lag behind the
/// commanded angle with a rate limit.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "schemas", derive(schemars::JsonSchema))]
#[serde(deny_unknown_fields, default)]
pub struct ServoParams {
    /// Largest servo speed under load. Not in the paper; the data sheet's no-load
    /// speed is ~0.1 s/60 deg (600 deg/s); calibrated to 350 deg/s so that, as in
    /// Fig. 14, speed grows about linearly to 2.5 Hz at 60 deg and at less than
    /// half that rate above (a 60 deg flap needs a peak servo speed of
    /// 2 pi f 30 deg = 377 deg/s at 2 Hz, 471 deg/s at 2.5 Hz).
    pub rate_limit_deg_s: f64,
    /// Time constant of each of the servo's two cascaded lags (position loop and
    /// horn inertia, see `servo.rs`). Assumed 12 ms: a step settles in ~60 ms,
    /// the usual figure for a standard-size digital servo under load.
    pub lag_time_constant_s: f64,
}

impl Default for ServoParams {
    fn default() -> Self {
        Self {
            rate_limit_deg_s: 350.0,
            lag_time_constant_s: 0.012,
        }
    }
}

/// The water.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "schemas", derive(schemars::JsonSchema))]
#[serde(deny_unknown_fields, default)]
pub struct FluidParams {
    /// rho of fresh water at 20 C.
    pub density_kg_m3: f64,
    /// nu of fresh water at 20 C, for the Reynolds number.
    pub kinematic_viscosity_m2_s: f64,
}

impl Default for FluidParams {
    fn default() -> Self {
        Self {
            density_kg_m3: 998.0,
            kinematic_viscosity_m2_s: 1.0e-6,
        }
    }
}

/// Hydrodynamic coefficients the paper leaves open.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "schemas", derive(schemars::JsonSchema))]
#[serde(deny_unknown_fields, default)]
pub struct HydroParams {
    /// tau of eq. (6): m(x) = 0.25 pi S_c^2 rho tau ("close to 1").
    pub added_mass_tau: f64,
    /// Surge drag coefficient on the frontal area of the head, 1/2 rho C A u|u|.
    /// Calibrated to 2.15 BL/s at 3 Hz, 60 deg (it lumps the form drag, skin
    /// friction and the drag increase of an undulating body).
    pub surge_drag_coefficient: f64,
    /// Cross-flow drag coefficient of each section, 1/2 rho C S |w| w per unit
    /// length (a flat plate normal to the flow has C ~ 1.2-2).
    pub crossflow_drag_coefficient: f64,
    /// Axial added mass of the fish as a fraction of its mass (a 5:1 prolate
    /// spheroid has 0.06; more with the fins).
    pub surge_added_mass_ratio: f64,
    /// Linear yaw damping (N m s/rad), for the boundary layer and the pectoral
    /// fins that cross-flow drag alone does not model. Calibrated to 0.01 so a
    /// turn keeps the paper's ~38 deg per beat + restore cycle: without it the
    /// head coasts on through the restore (58 deg per cycle).
    pub yaw_damping_n_m_s: f64,
    /// Kelvin-Voigt time constant of the silicone: joint damping c_i = K_i t_d.
    /// 8 ms is a loss factor of 2 pi 3 Hz t_d = 0.15 at 3 Hz, within the 0.1-0.3
    /// of cast silicone rubbers; the upper half of that range lets the tail lag
    /// enough to give the paper's Strouhal number.
    pub structural_damping_s: f64,
}

impl Default for HydroParams {
    fn default() -> Self {
        Self {
            added_mass_tau: 1.0,
            surge_drag_coefficient: 2.52,
            crossflow_drag_coefficient: 2.0,
            surge_added_mass_ratio: 0.1,
            yaw_damping_n_m_s: 0.01,
            structural_damping_s: 0.008,
        }
    }
}

/// How the tail is solved.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[cfg_attr(feature = "schemas", derive(schemars::JsonSchema))]
#[serde(rename_all = "snake_case")]
pub enum Mode {
    /// Link inertia, added mass, springs and damping, integrated in time.
    Dynamic,
    /// Eq. (10): the springs balance the hydrodynamic load at every instant.
    QuasiStatic,
}

/// Spring constants of the 3R PRBM.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[cfg_attr(feature = "schemas", derive(schemars::JsonSchema))]
#[serde(rename_all = "snake_case")]
pub enum StiffnessModel {
    /// H.-J. Su 2009: K_i = k_i EI / L with k = 3.51, 2.99, 2.58 (load independent).
    #[serde(rename = "su2009")]
    Su2009,
    /// Eq. (12): k_n = pi gamma_n^2 EI / L_c.
    Paper,
}

/// Where eq. (10) takes its lever arms.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[cfg_attr(feature = "schemas", derive(schemars::JsonSchema))]
#[serde(rename_all = "snake_case")]
pub enum LeverArms {
    /// From the deformed chain, load normal to the deformed links.
    Deformed,
    /// Along the undeformed axis, (x - gamma L_c), as eq. (10) is written.
    Undeformed,
}

/// Which kinematics the quasi-static load of eq. (6) is evaluated on.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[cfg_attr(feature = "schemas", derive(schemars::JsonSchema))]
#[serde(rename_all = "snake_case")]
pub enum LoadModel {
    /// The paper's: lateral velocity from eq. (16)-(17), slope tan(Phi) along the
    /// tail, eq. (6) with nothing else.
    Paper,
    /// Exact velocities and accelerations of the tail as a rigid continuation of
    /// the last vertebra (relative to the water, so the fish's own motion counts),
    /// eq. (6) plus the tail's own inertia and cross-flow drag.
    RigidTail,
}

/// Numerical and modelling choices.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "schemas", derive(schemars::JsonSchema))]
#[serde(deny_unknown_fields, default)]
pub struct ModelParams {
    pub mode: Mode,
    pub stiffness: StiffnessModel,
    pub lever_arms: LeverArms,
    /// Quasi-static mode only (the dynamic mode always uses the actual tail motion).
    pub load: LoadModel,
    /// Largest internal step; each `step(dt)` is cut into ceil(dt / this) equal
    /// substeps, so the result depends only on the servo stream.
    pub internal_dt_s: f64,
    /// Hold the head still (the paper's kinematics tests of Section IV.B, Fig. 11).
    pub head_fixed: bool,
}

impl Default for ModelParams {
    fn default() -> Self {
        Self {
            mode: Mode::Dynamic,
            stiffness: StiffnessModel::Su2009,
            lever_arms: LeverArms::Deformed,
            load: LoadModel::RigidTail,
            internal_dt_s: 0.005,
            head_fixed: false,
        }
    }
}

/// Everything the twin needs to know about one fish.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
#[cfg_attr(feature = "schemas", derive(schemars::JsonSchema))]
#[serde(deny_unknown_fields, default)]
pub struct FishParams {
    pub active_body: ActiveBodyParams,
    pub body: BodyParams,
    pub tail: TailParams,
    pub servo: ServoParams,
    pub fluid: FluidParams,
    pub hydro: HydroParams,
    pub model: ModelParams,
}

/// A parameter that makes no physical sense.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("invalid fish parameter {field} = {value}: {why}")]
pub struct ParamsError {
    pub field: &'static str,
    pub value: f64,
    pub why: &'static str,
}

impl FishParams {
    /// The twin's default (same as `Default`).
    pub fn calibrated() -> Self {
        Self::default()
    }

    /// The paper's simulation of Section III.
    pub fn paper() -> Self {
        let mut p = Self::default();
        p.model.mode = Mode::QuasiStatic;
        p.model.stiffness = StiffnessModel::Paper;
        p.model.lever_arms = LeverArms::Undeformed;
        p.model.load = LoadModel::Paper;
        p
    }

    /// Length of the rigid head: BL - L_a - L_c (Section IV.A: 123 mm).
    pub fn head_length_m(&self) -> f64 {
        self.body.body_length_m - self.active_body.length_m() - self.tail.length_m
    }

    /// Mass of the head: the total minus the active body and the tail.
    pub fn head_mass_kg(&self) -> f64 {
        self.body.mass_kg - self.body.active_body_mass_kg - self.tail.mass_kg()
    }

    /// Refuse parameters the model cannot run with, naming the field.
    pub fn validate(&self) -> Result<(), ParamsError> {
        let pos = |field, value: f64| {
            if value > 0.0 && value.is_finite() {
                Ok(())
            } else {
                Err(ParamsError {
                    field,
                    value,
                    why: "must be positive",
                })
            }
        };
        let n = self.active_body.vertebrae;
        if !(1..=crate::active::MAX_VERTEBRAE as u32).contains(&n) {
            return Err(ParamsError {
                field: "active_body.vertebrae",
                value: f64::from(n),
                why: "must be 1..=16",
            });
        }
        pos(
            "active_body.vertebra_length_m",
            self.active_body.vertebra_length_m,
        )?;
        pos(
            "active_body.wire_spacing_m",
            self.active_body.wire_spacing_m,
        )?;
        pos("active_body.reel_radius_m", self.active_body.reel_radius_m)?;
        pos("body.body_length_m", self.body.body_length_m)?;
        pos(
            "head length (body - active body - tail)",
            self.head_length_m(),
        )?;
        pos("head mass (mass - active body - tail)", self.head_mass_kg())?;
        pos("tail.length_m", self.tail.length_m)?;
        pos("tail.youngs_modulus_pa", self.tail.youngs_modulus_pa)?;
        pos("tail.base_thickness_m", self.tail.base_thickness_m)?;
        pos("tail.tip_thickness_m", self.tail.tip_thickness_m)?;
        pos("servo.rate_limit_deg_s", self.servo.rate_limit_deg_s)?;
        pos("model.internal_dt_s", self.model.internal_dt_s)?;
        pos("fluid.density_kg_m3", self.fluid.density_kg_m3)?;
        let g: f64 = self.tail.gamma.iter().sum();
        if (g - 1.0).abs() > 1e-6 || self.tail.gamma.iter().any(|&x| x <= 0.0) {
            return Err(ParamsError {
                field: "tail.gamma",
                value: g,
                why: "the four radius factors must be positive and sum to 1",
            });
        }
        let s = self.tail.strips_per_link;
        if !(1..=crate::tail::MAX_STRIPS_PER_LINK as u32).contains(&s) {
            return Err(ParamsError {
                field: "tail.strips_per_link",
                value: f64::from(s),
                why: "must be 1..=8",
            });
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn table_1_and_section_iv() {
        let p = FishParams::default();
        assert!((p.active_body.length_m() - 0.077).abs() < 1e-12);
        assert!((p.head_length_m() - 0.123).abs() < 1e-12);
        assert!(p.validate().is_ok());
        assert!(FishParams::paper().validate().is_ok());
        assert!(p.head_mass_kg() > 0.2);
    }

    #[test]
    fn toml_and_json_round_trip_and_partial_files() {
        let p = FishParams::paper();
        let t = toml::to_string(&p).unwrap();
        assert_eq!(toml::from_str::<FishParams>(&t).unwrap(), p);
        let j = serde_json::to_string(&p).unwrap();
        assert_eq!(serde_json::from_str::<FishParams>(&j).unwrap(), p);
        let q: FishParams = toml::from_str("[servo]\nrate_limit_deg_s = 300.0\n").unwrap();
        assert_eq!(q.servo.rate_limit_deg_s, 300.0);
        assert_eq!(q.tail, TailParams::default());
        let m: FishParams =
            serde_json::from_str(r#"{"model":{"mode":"quasi_static","stiffness":"su2009"}}"#)
                .unwrap();
        assert_eq!(m.model.mode, Mode::QuasiStatic);
        assert!(toml::from_str::<FishParams>("[servo]\nrate_limit = 3.0\n").is_err());
    }
}
