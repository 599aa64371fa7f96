//! The scenario file: a multi-fish mission test a user writes (TOML).
//!
//! A scenario names the tank, the fish (where each starts, how its body
//! differs from the twin's model, its firmware), the radio, the world's
//! faults and the operator's actions on a timeline, and what is expected.
//! The format is documented in `docs/scenarios.md`, with a JSON Schema in
//! `docs/scenario.schema.json`; `scenarios/` holds examples that the tests
//! also run.
//!
//! Reading is strict: an unknown key, a value of the wrong type or out of
//! range, an action after a mission no action names, two kinds of
//! expectation in one table: each is an error that names the file, the line
//! and the value. Nothing is clamped or guessed.

use std::collections::BTreeSet;
use std::path::{Path, PathBuf};
use std::time::Duration;

use serde::Deserialize;
use shoal_proto::messages::MissionRequest;
use shoal_proto::{FishId, Tank};
use shoal_sim::{ChannelConfig, PhysicsConfig};
use shoal_twin::FishParams;
use toml::Spanned;

use crate::fleet::{FishSetup, FleetSetup, Service};

/// A scenario file that cannot be played, and where.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{}{}: {message}", path.display(), line.map(|l| format!(":{l}")).unwrap_or_default())]
pub struct ScenarioError {
    pub path: PathBuf,
    /// 1-based, when the error has a place in the file.
    pub line: Option<usize>,
    pub message: String,
}

/// The longest scenario: an hour of fleet.
pub const MAX_DURATION_S: f64 = 3600.0;

// ---- The file as written (serde) ------------------------------------------

#[derive(Debug, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
/// A shoal scenario: a multi-fish mission test (`shoal test FILE`).
struct FileSpec {
    /// What the test is of, in words (default: the file's name).
    name: Option<String>,
    description: Option<String>,
    /// How long the scenario runs, in seconds of fleet time (at most 3600).
    #[schemars(with = "f64")]
    duration_s: Spanned<f64>,
    /// The seed of every random draw (radio, servo errors, camera noise,
    /// keys); `shoal test --seed N` plays another.
    #[serde(default = "default_seed")]
    seed: u64,
    /// The tank (default: the paper's 2 x 1 m, margin 0.03 m).
    tank: Option<TankSpec>,
    /// The radio channel of every fish (default: no loss).
    radio: Option<RadioSpec>,
    twin: Option<TwinSpec>,
    /// The fish (at least one).
    #[serde(default)]
    #[schemars(with = "Vec<FishSpec>")]
    fish: Vec<Spanned<FishSpec>>,
    /// The world's faults on the timeline.
    #[serde(default)]
    #[schemars(with = "Vec<FaultSpec>")]
    fault: Vec<Spanned<FaultSpec>>,
    /// The operator's actions on the timeline.
    #[serde(default)]
    #[schemars(with = "Vec<ActionSpec>")]
    action: Vec<Spanned<ActionSpec>>,
    /// What is expected: each one line of the report, pass or fail.
    #[serde(default)]
    #[schemars(with = "Vec<ExpectSpec>")]
    expect: Vec<Spanned<ExpectSpec>>,
}

fn default_seed() -> u64 {
    1
}

#[derive(Debug, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
struct TankSpec {
    /// Along x (default 2.0).
    length_m: Option<f64>,
    /// Along y (default 1.0).
    width_m: Option<f64>,
    /// How close to a wall the fence lets a fish's head come (default 0.03).
    margin_m: Option<f64>,
}

#[derive(Debug, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
struct RadioSpec {
    /// Byte loss rate, both ways.
    loss: Option<f64>,
    /// Bit flip rate.
    flip: Option<f64>,
    /// One-way latency, 0..=1000 ms.
    latency_ms: Option<f64>,
}

#[derive(Debug, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
struct TwinSpec {
    /// A `FishParams` file (any subset, as `shoal twin --params`), relative
    /// to the scenario file.
    params_file: Option<String>,
}

#[derive(Debug, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
struct FishSpec {
    /// 1..=250, each fish once.
    id: u8,
    /// Where O' (the body's origin) starts, and the heading (default: as
    /// `shoal up` places the fish: x = 0.3 m, spread across the width).
    start: Option<StartSpec>,
    #[serde(default)]
    firmware: Firmware,
    /// Factors on the twin's calibrated fish for the true body.
    body: Option<BodySpec>,
}

#[derive(Debug, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
struct StartSpec {
    x_m: f64,
    y_m: f64,
    #[serde(default)]
    heading_deg: f64,
}

/// Which firmware a fish runs.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Deserialize, schemars::JsonSchema)]
#[serde(rename_all = "snake_case")]
pub enum Firmware {
    /// The sim's Rust firmware (the logic of `firmware/`, sample for sample).
    #[default]
    Rust,
    /// The compiled firmware on an emulated ATmega328P (simavr): real
    /// processes and PTYs, so only on the real-time engine.
    Avr,
}

#[derive(Debug, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
/// The fish's true body as factors (0.2..=5) on the twin's calibrated
/// fish; a factor not given is the sim's default perturbation.
struct BodySpec {
    surge_drag: Option<f64>,
    crossflow_drag: Option<f64>,
    yaw_damping: Option<f64>,
    /// The tail's Young's modulus.
    tail_stiffness: Option<f64>,
    /// The servo's rate limit.
    servo_rate: Option<f64>,
    added_mass: Option<f64>,
    /// The camera's noise on this fish (standard deviations, not factors).
    camera_noise_m: Option<f64>,
    camera_noise_deg: Option<f64>,
}

#[derive(Debug, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
struct FaultSpec {
    kind: FaultKindSpec,
    /// When it starts.
    at_s: f64,
    /// When it ends (radio_outage, radio_loss, camera_dropout).
    until_s: Option<f64>,
    /// The fish it happens to (radio_outage and reboot need one; radio_loss
    /// and camera_dropout without one are of every fish).
    fish: Option<u8>,
    /// radio_loss: the byte loss rate while it lasts.
    loss: Option<f64>,
    /// restart: which service.
    service: Option<ServiceSpec>,
}

#[derive(Debug, Clone, Copy, Deserialize, schemars::JsonSchema)]
#[serde(rename_all = "snake_case")]
enum FaultKindSpec {
    /// Nothing crosses the fish's radio, either way.
    RadioOutage,
    /// The radio loses bytes at `loss`.
    RadioLoss,
    /// The fish's board resets (its EEPROM kept).
    Reboot,
    /// The camera does not see the fish.
    CameraDropout,
    /// A service restarts (its state from its journal or checkpoint).
    Restart,
}

#[derive(Debug, Clone, Copy, Deserialize, schemars::JsonSchema)]
#[serde(rename_all = "snake_case")]
enum ServiceSpec {
    Missions,
    Twin,
    Bridge,
}

#[derive(Debug, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
struct ActionSpec {
    /// For `after`, `abort` and `expect.mission` to refer to.
    name: Option<String>,
    /// When (seconds from the start); or `after`.
    at_s: Option<f64>,
    /// When the mission of the action of this name has ended (or was refused).
    after: Option<String>,
    /// With `after`: how long after.
    #[serde(default)]
    delay_s: f64,
    /// The mission's fish: one (POST /api/fish/{id}/missions) or a list (a
    /// fleet mission, POST /api/fleet/missions).
    fish: Option<FishSel>,
    /// Any mission the REST API takes (the same JSON: kind = "swim", ...).
    mission: Option<MissionRequest>,
    /// A refusal's advice (`instead`) is submitted as it is, when it says.
    #[serde(default)]
    take_advice: bool,
    /// An e-stop of the whole fleet (it latches).
    #[serde(default)]
    estop: bool,
    /// Reset the e-stop latch.
    #[serde(default)]
    release: bool,
    /// Abort the mission(s) of the action of this name.
    abort: Option<String>,
}

#[derive(Debug, Clone, Deserialize, schemars::JsonSchema)]
#[serde(untagged)]
enum FishSel {
    One(u8),
    Many(Vec<u8>),
}

#[derive(Debug, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
/// One expectation: one kind of check per table.
struct ExpectSpec {
    /// Its words in the report (default: made from the check).
    name: Option<String>,
    /// A mission (the action's name) and how it ends.
    mission: Option<String>,
    state: Option<EndState>,
    /// The mission's reason (or the refusal's words) contains this.
    reason_contains: Option<String>,
    /// A refusal's HTTP status (400, 404, 409, 503).
    status: Option<u16>,
    /// The fish of a position, heading or wall contact check.
    fish: Option<u8>,
    /// The time of a position or heading check.
    by_s: Option<f64>,
    /// Where the fish (O', its truth) is at `by_s`.
    near: Option<PointSpec>,
    /// How far from `near` it may be (default 0.1 m).
    within_m: Option<f64>,
    /// The fish's heading at `by_s` (its mean over the second before).
    heading_deg: Option<f64>,
    heading_within_deg: Option<f64>,
    /// Wall contact over a window (all fish unless `fish`).
    max_wall_contact_s: Option<f64>,
    /// The window of a wall contact check (default: the whole scenario).
    from_s: Option<f64>,
    until_s: Option<f64>,
    /// The closest any two fish's midlines may come.
    min_fish_gap_m: Option<f64>,
    /// The latest published twin against the truth at the same moment, at
    /// every camera frame (all fish unless `fish`).
    twin_error_p95_m: Option<f64>,
    twin_heading_error_p95_deg: Option<f64>,
    /// From an e-stop to the stop applied on every fish.
    estop_latency_max_s: Option<f64>,
    /// The share of the radio's air time a fish's link used.
    radio_busy_max: Option<f64>,
}

#[derive(Debug, Clone, Copy, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
struct PointSpec {
    x_m: f64,
    y_m: f64,
}

/// How a mission ended, as a test expects it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize, schemars::JsonSchema)]
#[serde(rename_all = "snake_case")]
pub enum EndState {
    /// Refused when asked (the answer was an error: 400, 404, 409).
    Refused,
    /// Accepted (it started, or was queued).
    Accepted,
    Succeeded,
    /// Succeeded, shortened by the fence (its reason says so).
    CutShort,
    Failed,
    Aborted,
}

impl EndState {
    pub fn as_str(self) -> &'static str {
        match self {
            EndState::Refused => "refused",
            EndState::Accepted => "accepted",
            EndState::Succeeded => "succeeded",
            EndState::CutShort => "cut_short",
            EndState::Failed => "failed",
            EndState::Aborted => "aborted",
        }
    }
}

// ---- The scenario as played --------------------------------------------------

/// A scenario read and checked.
#[derive(Debug, Clone)]
pub struct Scenario {
    pub path: PathBuf,
    pub name: String,
    pub description: Option<String>,
    pub duration: Duration,
    /// The seed when none is given on the command line.
    pub seed: u64,
    /// The fleet (its seed is set when played).
    pub setup: FleetSetup,
    pub firmware: Vec<(FishId, Firmware)>,
    pub faults: Vec<Fault>,
    pub actions: Vec<Action>,
    pub expects: Vec<Expect>,
}

#[derive(Debug, Clone, PartialEq)]
pub struct Fault {
    pub line: usize,
    pub at: Duration,
    pub until: Option<Duration>,
    pub fish: Option<FishId>,
    pub kind: FaultKind,
}

#[derive(Debug, Clone, Copy, PartialEq)]
pub enum FaultKind {
    /// The fish's radio is silent from `at` to `until`.
    RadioOutage,
    /// Bytes are lost at this rate from `at` to `until`.
    RadioLoss(f64),
    /// The fish reboots at `at`.
    Reboot,
    /// The camera does not see the fish from `at` to `until`.
    CameraDropout,
    /// A service restarts at `at`.
    Restart(Service),
}

#[derive(Debug, Clone, PartialEq)]
pub struct Action {
    pub line: usize,
    pub name: Option<String>,
    pub when: When,
    pub what: Do,
}

#[derive(Debug, Clone, PartialEq)]
pub enum When {
    At(Duration),
    /// `delay` after the mission(s) of the named action ended.
    After {
        action: String,
        delay: Duration,
    },
}

#[derive(Debug, Clone, PartialEq)]
pub enum Do {
    Mission {
        fish: Vec<FishId>,
        mission: MissionRequest,
        take_advice: bool,
    },
    Estop,
    Release,
    Abort(String),
}

#[derive(Debug, Clone, PartialEq)]
pub struct Expect {
    pub line: usize,
    /// What the report calls it.
    pub label: String,
    pub check: Check,
}

#[derive(Debug, Clone, PartialEq)]
pub enum Check {
    MissionEnds {
        action: String,
        state: EndState,
        reason_contains: Option<String>,
        status: Option<u16>,
    },
    Position {
        fish: FishId,
        by: Duration,
        x_m: f64,
        y_m: f64,
        within_m: f64,
    },
    Heading {
        fish: FishId,
        by: Duration,
        heading_deg: f64,
        within_deg: f64,
    },
    WallContact {
        fish: Option<FishId>,
        from: Duration,
        until: Option<Duration>,
        max_s: f64,
    },
    FishGap {
        min_m: f64,
    },
    TwinError {
        fish: Option<FishId>,
        p95_m: Option<f64>,
        p95_deg: Option<f64>,
    },
    EstopLatency {
        max_s: f64,
    },
    RadioBusy {
        fish: Option<FishId>,
        max_fraction: f64,
    },
}

// ---- Reading -----------------------------------------------------------------

/// Read and check a scenario file.
pub fn read(path: &Path) -> Result<Scenario, ScenarioError> {
    let text = std::fs::read_to_string(path).map_err(|e| ScenarioError {
        path: path.to_path_buf(),
        line: None,
        message: format!("cannot read it: {e}"),
    })?;
    parse(path, &text)
}

/// The 1-based line of byte `offset` of `text`.
fn line_of(text: &str, offset: usize) -> usize {
    text[..offset.min(text.len())].matches('\n').count() + 1
}

struct Ctx<'a> {
    path: &'a Path,
    text: &'a str,
}

impl Ctx<'_> {
    fn err(&self, line: usize, message: impl Into<String>) -> ScenarioError {
        ScenarioError {
            path: self.path.to_path_buf(),
            line: Some(line),
            message: message.into(),
        }
    }

    fn line<T>(&self, s: &Spanned<T>) -> usize {
        line_of(self.text, s.span().start)
    }
}

fn seconds(ctx: &Ctx, line: usize, field: &str, v: f64) -> Result<Duration, ScenarioError> {
    if !(v.is_finite() && (0.0..=MAX_DURATION_S).contains(&v)) {
        return Err(ctx.err(
            line,
            format!("{field} = {v} is out of range: 0..={MAX_DURATION_S} s"),
        ));
    }
    Ok(Duration::from_secs_f64(v))
}

fn fish_id(
    ctx: &Ctx,
    line: usize,
    field: &str,
    n: u8,
    known: &BTreeSet<FishId>,
) -> Result<FishId, ScenarioError> {
    let id = FishId::new(n)
        .map_err(|_| ctx.err(line, format!("{field} = {n} is not a fish id: 1..=250")))?;
    if !known.is_empty() && !known.contains(&id) {
        let list: Vec<String> = known.iter().map(|f| f.to_string()).collect();
        return Err(ctx.err(
            line,
            format!(
                "{field} = {n}: no such fish in this scenario (its fish: {})",
                list.join(", ")
            ),
        ));
    }
    Ok(id)
}

/// Parse a scenario from `text` (`path` names it in errors and anchors
/// relative paths).
/// The scenario file's JSON Schema (checked in as
/// `docs/scenario.schema.json`; a test keeps the two the same). It says what
/// keys and types a file may have; ranges and the rules between keys (an
/// action does one thing, a fault's kind needs its fish) are the reader's,
/// with errors that name the line.
pub fn json_schema() -> serde_json::Value {
    let mut schema = serde_json::to_value(schemars::schema_for!(FileSpec)).unwrap_or_default();
    strip_null(&mut schema);
    if let Some(o) = schema.as_object_mut() {
        o.insert(
            "$id".into(),
            "https://shoal.invalid/docs/scenario.schema.json".into(),
        );
        o.insert("title".into(), "shoal scenario".into());
    }
    schema
}

/// TOML has no null: an optional key is one left out. schemars writes an
/// `Option` as "this or null"; the schema says "this".
fn strip_null(v: &mut serde_json::Value) {
    use serde_json::Value;
    match v {
        Value::Object(o) => {
            if let Some(Value::Array(types)) = o.get_mut("type") {
                types.retain(|t| t != "null");
                if types.len() == 1 {
                    let only = types[0].clone();
                    o.insert("type".into(), only);
                }
            }
            if let Some(Value::Array(any)) = o.get_mut("anyOf") {
                any.retain(|s| s.get("type").is_none_or(|t| t != "null"));
                if any.len() == 1 {
                    let only = any.remove(0);
                    o.remove("anyOf");
                    if let Value::Object(inner) = only {
                        o.extend(inner);
                    }
                }
            }
            o.values_mut().for_each(strip_null);
        }
        Value::Array(a) => a.iter_mut().for_each(strip_null),
        _ => {}
    }
}

pub fn parse(path: &Path, text: &str) -> Result<Scenario, ScenarioError> {
    let ctx = Ctx { path, text };
    let spec: FileSpec = toml::from_str(text).map_err(|e| {
        let line = e.span().map(|s| line_of(text, s.start));
        ScenarioError {
            path: path.to_path_buf(),
            line,
            message: e.message().to_string(),
        }
    })?;
    let duration_line = ctx.line(&spec.duration_s);
    let duration = seconds(
        &ctx,
        duration_line,
        "duration_s",
        *spec.duration_s.get_ref(),
    )?;
    if duration.is_zero() {
        return Err(ctx.err(
            duration_line,
            "duration_s = 0: a scenario must last some time",
        ));
    }

    let mut tank = Tank::default();
    if let Some(t) = &spec.tank {
        tank.length_m = t.length_m.unwrap_or(tank.length_m);
        tank.width_m = t.width_m.unwrap_or(tank.width_m);
        tank.margin_m = t.margin_m.unwrap_or(tank.margin_m);
    }
    tank.validate().map_err(|e| ScenarioError {
        path: path.to_path_buf(),
        line: text.find("[tank]").map(|o| line_of(text, o)),
        message: format!("[tank]: {e}"),
    })?;

    let mut channel = ChannelConfig::default();
    if let Some(r) = &spec.radio {
        let line = text.find("[radio]").map(|o| line_of(text, o)).unwrap_or(1);
        if let Some(l) = r.loss {
            channel.loss = rate(&ctx, line, "radio.loss", l)?;
        }
        if let Some(f) = r.flip {
            channel.flip = rate(&ctx, line, "radio.flip", f)?;
        }
        if let Some(ms) = r.latency_ms {
            if !(ms.is_finite() && (0.0..=1000.0).contains(&ms)) {
                return Err(ctx.err(
                    line,
                    format!("radio.latency_ms = {ms} is out of range: 0..=1000"),
                ));
            }
            channel.latency = Duration::from_secs_f64(ms / 1000.0);
        }
    }

    let mut twin_params = FishParams::default();
    if let Some(file) = spec.twin.as_ref().and_then(|t| t.params_file.as_ref()) {
        let line = text
            .find("params_file")
            .map(|o| line_of(text, o))
            .unwrap_or(1);
        let p = path.parent().unwrap_or(Path::new(".")).join(file);
        let body = std::fs::read_to_string(&p).map_err(|e| {
            ctx.err(
                line,
                format!(
                    "twin.params_file = {file:?}: cannot read {}: {e}",
                    p.display()
                ),
            )
        })?;
        twin_params = toml::from_str(&body).map_err(|e| {
            ctx.err(
                line,
                format!("twin.params_file = {file:?}: {}", e.message()),
            )
        })?;
        twin_params
            .validate()
            .map_err(|e| ctx.err(line, format!("twin.params_file = {file:?}: {e}")))?;
    }

    // The fish: as `shoal up` places them unless a start is given.
    if spec.fish.is_empty() {
        return Err(ctx.err(1, "no [[fish]]: a scenario needs at least one fish"));
    }
    let count = spec.fish.len().min(250) as u8;
    let mut fish = Vec::new();
    let mut firmware = Vec::new();
    let mut known = BTreeSet::new();
    for (n, s) in spec.fish.iter().enumerate() {
        let line = ctx.line(s);
        let f = s.get_ref();
        let id = fish_id(&ctx, line, "fish.id", f.id, &BTreeSet::new())?;
        if !known.insert(id) {
            return Err(ctx.err(
                line,
                format!("fish.id = {}: that fish is already given", f.id),
            ));
        }
        let (x_m, y_m, heading_deg) = match &f.start {
            Some(st) => (st.x_m, st.y_m, st.heading_deg),
            None => {
                let (x, y) = shoal_sim::start_position(n as u8 + 1, count, &tank);
                (x, y, 0.0)
            }
        };
        if !(heading_deg.is_finite()) {
            return Err(ctx.err(
                line,
                format!("fish.start.heading_deg = {heading_deg} is not a number"),
            ));
        }
        if !(x_m.is_finite()
            && y_m.is_finite()
            && x_m > 0.0
            && x_m < tank.length_m
            && y_m > 0.0
            && y_m < tank.width_m)
        {
            return Err(ctx.err(
                line,
                format!(
                    "fish {id}: start ({x_m}, {y_m}) m is outside the {} x {} m tank",
                    tank.length_m, tank.width_m
                ),
            ));
        }
        let physics = body(&ctx, line, f.body.as_ref())?;
        firmware.push((id, f.firmware));
        fish.push(FishSetup {
            id,
            x_m,
            y_m,
            heading_deg,
            physics,
        });
    }

    let mut faults = Vec::new();
    for s in &spec.fault {
        faults.push(fault(&ctx, s, &known)?);
    }

    // Actions: names first, so `after` and `abort` can refer to any of them.
    let mut names = BTreeSet::new();
    for s in &spec.action {
        if let Some(n) = &s.get_ref().name {
            if !names.insert(n.clone()) {
                return Err(ctx.err(ctx.line(s), format!("action name {n:?} is used twice")));
            }
        }
    }
    let mut actions = Vec::new();
    for s in &spec.action {
        actions.push(action(&ctx, s, &known, &names, &tank)?);
    }
    let mut expects = Vec::new();
    for s in &spec.expect {
        expects.push(expect(&ctx, s, &known, &names)?);
    }

    let mut setup = FleetSetup::like_shoal_up(1, spec.seed);
    setup.tank = tank;
    setup.fish = fish;
    setup.channel = channel;
    setup.twin_params = twin_params;
    Ok(Scenario {
        path: path.to_path_buf(),
        name: spec.name.unwrap_or_else(|| {
            path.file_stem()
                .map(|s| s.to_string_lossy().into_owned())
                .unwrap_or_else(|| "scenario".into())
        }),
        description: spec.description,
        duration,
        seed: spec.seed,
        setup,
        firmware,
        faults,
        actions,
        expects,
    })
}

fn rate(ctx: &Ctx, line: usize, field: &str, v: f64) -> Result<f64, ScenarioError> {
    if !(v.is_finite() && (0.0..=1.0).contains(&v)) {
        return Err(ctx.err(line, format!("{field} = {v} is out of range: 0..=1")));
    }
    Ok(v)
}

/// The fish's true body: the twin's calibrated fish times the factors given;
/// without any, the sim's default perturbation.
fn body(ctx: &Ctx, line: usize, b: Option<&BodySpec>) -> Result<PhysicsConfig, ScenarioError> {
    let mut physics = PhysicsConfig::default();
    let Some(b) = b else {
        return Ok(physics);
    };
    let base = FishParams::default();
    let factor = |name: &str, v: Option<f64>, default: f64| -> Result<f64, ScenarioError> {
        match v {
            None => Ok(default),
            Some(f) if f.is_finite() && (0.2..=5.0).contains(&f) => Ok(f),
            Some(f) => Err(ctx.err(
                line,
                format!("fish.body.{name} = {f} is out of range: a factor 0.2..=5"),
            )),
        }
    };
    // Each true value: the twin's times the factor given, else the sim's own.
    let sim = physics.params.clone();
    let scaled = |name: &str, given: Option<f64>, base_v: f64, sim_v: f64| {
        factor(name, given, sim_v / base_v).map(|f| base_v * f)
    };
    let p = &mut physics.params;
    p.hydro.surge_drag_coefficient = scaled(
        "surge_drag",
        b.surge_drag,
        base.hydro.surge_drag_coefficient,
        sim.hydro.surge_drag_coefficient,
    )?;
    p.hydro.crossflow_drag_coefficient = scaled(
        "crossflow_drag",
        b.crossflow_drag,
        base.hydro.crossflow_drag_coefficient,
        sim.hydro.crossflow_drag_coefficient,
    )?;
    p.hydro.yaw_damping_n_m_s = scaled(
        "yaw_damping",
        b.yaw_damping,
        base.hydro.yaw_damping_n_m_s,
        sim.hydro.yaw_damping_n_m_s,
    )?;
    p.tail.youngs_modulus_pa = scaled(
        "tail_stiffness",
        b.tail_stiffness,
        base.tail.youngs_modulus_pa,
        sim.tail.youngs_modulus_pa,
    )?;
    p.servo.rate_limit_deg_s = scaled(
        "servo_rate",
        b.servo_rate,
        base.servo.rate_limit_deg_s,
        sim.servo.rate_limit_deg_s,
    )?;
    p.hydro.added_mass_tau = scaled(
        "added_mass",
        b.added_mass,
        base.hydro.added_mass_tau,
        sim.hydro.added_mass_tau,
    )?;
    for (name, v, max) in [
        ("camera_noise_m", b.camera_noise_m, 0.1),
        ("camera_noise_deg", b.camera_noise_deg, 30.0),
    ] {
        if let Some(v) = v {
            if !(v.is_finite() && (0.0..=max).contains(&v)) {
                return Err(ctx.err(
                    line,
                    format!("fish.body.{name} = {v} is out of range: 0..={max}"),
                ));
            }
        }
    }
    if let Some(v) = b.camera_noise_m {
        physics.position_noise_m = v;
    }
    if let Some(v) = b.camera_noise_deg {
        physics.heading_noise_deg = v;
    }
    physics
        .params
        .validate()
        .map_err(|e| ctx.err(line, format!("fish.body: {e}")))?;
    Ok(physics)
}

fn fault(
    ctx: &Ctx,
    s: &Spanned<FaultSpec>,
    known: &BTreeSet<FishId>,
) -> Result<Fault, ScenarioError> {
    let line = ctx.line(s);
    let f = s.get_ref();
    let at = seconds(ctx, line, "fault.at_s", f.at_s)?;
    let until = f
        .until_s
        .map(|u| seconds(ctx, line, "fault.until_s", u))
        .transpose()?;
    if let Some(u) = until {
        if u <= at {
            return Err(ctx.err(
                line,
                format!(
                    "fault.until_s = {} is not after at_s = {}",
                    u.as_secs_f64(),
                    f.at_s
                ),
            ));
        }
    }
    let fish = f
        .fish
        .map(|n| fish_id(ctx, line, "fault.fish", n, known))
        .transpose()?;
    let needs_fish = |what: &str| -> Result<(), ScenarioError> {
        if fish.is_none() {
            return Err(ctx.err(
                line,
                format!("a {what} fault needs the fish it happens to: fish = N"),
            ));
        }
        Ok(())
    };
    let needs_until = |what: &str| -> Result<(), ScenarioError> {
        if until.is_none() {
            return Err(ctx.err(line, format!("a {what} fault lasts: give until_s")));
        }
        Ok(())
    };
    let kind = match f.kind {
        FaultKindSpec::RadioOutage => {
            needs_fish("radio_outage")?;
            needs_until("radio_outage")?;
            FaultKind::RadioOutage
        }
        FaultKindSpec::RadioLoss => {
            needs_until("radio_loss")?;
            let loss = f
                .loss
                .ok_or_else(|| ctx.err(line, "a radio_loss fault needs its rate: loss = 0.05"))?;
            FaultKind::RadioLoss(rate(ctx, line, "fault.loss", loss)?)
        }
        FaultKindSpec::Reboot => {
            needs_fish("reboot")?;
            FaultKind::Reboot
        }
        FaultKindSpec::CameraDropout => {
            needs_until("camera_dropout")?;
            FaultKind::CameraDropout
        }
        FaultKindSpec::Restart => {
            let service = f.service.ok_or_else(|| {
                ctx.err(line, "a restart fault needs its service: service = \"missions\" | \"twin\" | \"bridge\"")
            })?;
            FaultKind::Restart(match service {
                ServiceSpec::Missions => Service::Missions,
                ServiceSpec::Twin => Service::Twin,
                ServiceSpec::Bridge => Service::Bridge,
            })
        }
    };
    if f.loss.is_some() && !matches!(kind, FaultKind::RadioLoss(_)) {
        return Err(ctx.err(line, "loss is only for a radio_loss fault"));
    }
    if f.service.is_some() && !matches!(kind, FaultKind::Restart(_)) {
        return Err(ctx.err(line, "service is only for a restart fault"));
    }
    Ok(Fault {
        line,
        at,
        until,
        fish,
        kind,
    })
}

fn action(
    ctx: &Ctx,
    s: &Spanned<ActionSpec>,
    known: &BTreeSet<FishId>,
    names: &BTreeSet<String>,
    tank: &Tank,
) -> Result<Action, ScenarioError> {
    let line = ctx.line(s);
    let a = s.get_ref();
    let when = match (&a.at_s, &a.after) {
        (Some(t), None) => When::At(seconds(ctx, line, "action.at_s", *t)?),
        (None, Some(name)) => {
            if !names.contains(name) {
                return Err(ctx.err(
                    line,
                    format!("action.after = {name:?}: no action has that name"),
                ));
            }
            When::After {
                action: name.clone(),
                delay: seconds(ctx, line, "action.delay_s", a.delay_s)?,
            }
        }
        (Some(_), Some(_)) => return Err(ctx.err(line, "an action has at_s or after, not both")),
        (None, None) => {
            return Err(ctx.err(
                line,
                "an action needs a time: at_s = T, or after = \"name\"",
            ))
        }
    };
    if a.at_s.is_some() && a.delay_s != 0.0 {
        return Err(ctx.err(
            line,
            "delay_s is for after = \"name\"; with at_s give the time itself",
        ));
    }
    let kinds = [a.mission.is_some(), a.estop, a.release, a.abort.is_some()]
        .iter()
        .filter(|k| **k)
        .count();
    if kinds != 1 {
        return Err(ctx.err(
            line,
            "an action does one thing: mission = {...}, estop = true, release = true or abort = \"name\"",
        ));
    }
    let what = if let Some(mission) = a.mission {
        let fish = match &a.fish {
            None => {
                return Err(ctx.err(
                    line,
                    "a mission needs its fish: fish = N, or fish = [N, ...]",
                ))
            }
            Some(FishSel::One(n)) => vec![fish_id(ctx, line, "action.fish", *n, known)?],
            Some(FishSel::Many(v)) if v.is_empty() => {
                return Err(ctx.err(
                    line,
                    "action.fish = []: a fleet mission needs at least one fish",
                ))
            }
            Some(FishSel::Many(v)) => v
                .iter()
                .map(|n| fish_id(ctx, line, "action.fish", *n, known))
                .collect::<Result<_, _>>()?,
        };
        // What the REST API would refuse with a 400 is an error in the file,
        // not a test of a refusal (a wall is: that is the fence's 409).
        shoal_proto::mission::validate(&mission, tank).map_err(|e| {
            ctx.err(
                line,
                format!(
                    "action.mission: {}{}",
                    e.field.map(|f| format!("{f}: ")).unwrap_or_default(),
                    e.error
                ),
            )
        })?;
        Do::Mission {
            fish,
            mission,
            take_advice: a.take_advice,
        }
    } else {
        if a.fish.is_some() {
            return Err(ctx.err(line, "fish is for a mission action"));
        }
        if a.take_advice {
            return Err(ctx.err(line, "take_advice is for a mission action"));
        }
        if a.estop {
            Do::Estop
        } else if a.release {
            Do::Release
        } else {
            let name = a.abort.clone().unwrap_or_default();
            if !names.contains(&name) {
                return Err(ctx.err(
                    line,
                    format!("action.abort = {name:?}: no action has that name"),
                ));
            }
            Do::Abort(name)
        }
    };
    Ok(Action {
        line,
        name: a.name.clone(),
        when,
        what,
    })
}

fn expect(
    ctx: &Ctx,
    s: &Spanned<ExpectSpec>,
    known: &BTreeSet<FishId>,
    names: &BTreeSet<String>,
) -> Result<Expect, ScenarioError> {
    let line = ctx.line(s);
    let e = s.get_ref();
    let fish = e
        .fish
        .map(|n| fish_id(ctx, line, "expect.fish", n, known))
        .transpose()?;
    let from = seconds(ctx, line, "expect.from_s", e.from_s.unwrap_or(0.0))?;
    let until = e
        .until_s
        .map(|u| seconds(ctx, line, "expect.until_s", u))
        .transpose()?;
    let positive = |field: &str, v: f64| -> Result<f64, ScenarioError> {
        if !(v.is_finite() && v >= 0.0) {
            return Err(ctx.err(line, format!("expect.{field} = {v} must be a number >= 0")));
        }
        Ok(v)
    };
    let mut checks = Vec::new();
    if let Some(action) = &e.mission {
        if !names.contains(action) {
            return Err(ctx.err(
                line,
                format!("expect.mission = {action:?}: no action has that name"),
            ));
        }
        let state = e.state.ok_or_else(|| {
            ctx.err(
                line,
                "expect.mission needs the state it ends in: state = \"succeeded\" | ...",
            )
        })?;
        checks.push(Check::MissionEnds {
            action: action.clone(),
            state,
            reason_contains: e.reason_contains.clone(),
            status: e.status,
        });
    } else if e.state.is_some() || e.reason_contains.is_some() || e.status.is_some() {
        return Err(ctx.err(
            line,
            "state, reason_contains and status are for expect.mission = \"name\"",
        ));
    }
    if let Some(p) = e.near {
        let fish = fish.ok_or_else(|| ctx.err(line, "expect.near needs the fish: fish = N"))?;
        let by = e
            .by_s
            .ok_or_else(|| ctx.err(line, "expect.near needs the time: by_s = T"))?;
        checks.push(Check::Position {
            fish,
            by: seconds(ctx, line, "expect.by_s", by)?,
            x_m: p.x_m,
            y_m: p.y_m,
            within_m: positive("within_m", e.within_m.unwrap_or(0.1))?,
        });
    } else if e.within_m.is_some() {
        return Err(ctx.err(line, "within_m is for expect.near"));
    }
    if let Some(h) = e.heading_deg {
        let fish =
            fish.ok_or_else(|| ctx.err(line, "expect.heading_deg needs the fish: fish = N"))?;
        let by = e
            .by_s
            .ok_or_else(|| ctx.err(line, "expect.heading_deg needs the time: by_s = T"))?;
        checks.push(Check::Heading {
            fish,
            by: seconds(ctx, line, "expect.by_s", by)?,
            heading_deg: h,
            within_deg: positive("heading_within_deg", e.heading_within_deg.unwrap_or(10.0))?,
        });
    } else if e.heading_within_deg.is_some() {
        return Err(ctx.err(line, "heading_within_deg is for expect.heading_deg"));
    }
    if e.by_s.is_some() && e.near.is_none() && e.heading_deg.is_none() {
        return Err(ctx.err(line, "by_s is for expect.near or expect.heading_deg"));
    }
    if let Some(max) = e.max_wall_contact_s {
        checks.push(Check::WallContact {
            fish,
            from,
            until,
            max_s: positive("max_wall_contact_s", max)?,
        });
    } else if e.from_s.is_some() || e.until_s.is_some() {
        return Err(ctx.err(line, "from_s and until_s are for expect.max_wall_contact_s"));
    }
    if let Some(m) = e.min_fish_gap_m {
        checks.push(Check::FishGap {
            min_m: positive("min_fish_gap_m", m)?,
        });
    }
    if e.twin_error_p95_m.is_some() || e.twin_heading_error_p95_deg.is_some() {
        checks.push(Check::TwinError {
            fish,
            p95_m: e
                .twin_error_p95_m
                .map(|v| positive("twin_error_p95_m", v))
                .transpose()?,
            p95_deg: e
                .twin_heading_error_p95_deg
                .map(|v| positive("twin_heading_error_p95_deg", v))
                .transpose()?,
        });
    }
    if let Some(m) = e.estop_latency_max_s {
        checks.push(Check::EstopLatency {
            max_s: positive("estop_latency_max_s", m)?,
        });
    }
    if let Some(m) = e.radio_busy_max {
        checks.push(Check::RadioBusy {
            fish,
            max_fraction: rate(ctx, line, "expect.radio_busy_max", m)?,
        });
    }
    let check = match checks.len() {
        1 => checks.remove(0),
        0 => return Err(ctx.err(
            line,
            "an [[expect]] needs what it expects: mission, near, heading_deg, max_wall_contact_s, \
                 min_fish_gap_m, twin_error_p95_m, estop_latency_max_s or radio_busy_max",
        )),
        _ => {
            return Err(ctx.err(
                line,
                "an [[expect]] expects one thing: split it into two tables",
            ))
        }
    };
    if fish.is_some()
        && matches!(
            check,
            Check::MissionEnds { .. } | Check::FishGap { .. } | Check::EstopLatency { .. }
        )
    {
        return Err(ctx.err(line, "fish does not apply to this expectation"));
    }
    Ok(Expect {
        line,
        label: e.name.clone().unwrap_or_else(|| describe(&check)),
        check,
    })
}

/// What an expectation says, for the report.
pub fn describe(c: &Check) -> String {
    let who = |f: &Option<FishId>| {
        f.map(|f| format!("fish {f}"))
            .unwrap_or_else(|| "every fish".into())
    };
    match c {
        Check::MissionEnds { action, state, .. } => format!("mission {action} {}", state.as_str()),
        Check::Position {
            fish, by, x_m, y_m, ..
        } => {
            format!(
                "fish {fish} near ({x_m:.2}, {y_m:.2}) m by {:.1} s",
                by.as_secs_f64()
            )
        }
        Check::Heading {
            fish,
            by,
            heading_deg,
            ..
        } => format!(
            "fish {fish} heading {heading_deg:.0} deg by {:.1} s",
            by.as_secs_f64()
        ),
        Check::WallContact { fish, .. } => format!("{} wall contact", who(fish)),
        Check::FishGap { .. } => "fish keep apart".into(),
        Check::TwinError { fish, .. } => format!("twin of {} against the truth", who(fish)),
        Check::EstopLatency { .. } => "e-stop reaches every fish".into(),
        Check::RadioBusy { fish, .. } => format!("radio air time of {}", who(fish)),
    }
}

#[cfg(test)]
mod tests;
