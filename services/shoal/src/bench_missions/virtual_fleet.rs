//! The campaign's virtual engine (the default): the same operator on the
//! virtual fleet of `shoal-scenario` (the sim's physics and firmware, the
//! bridge's link core over the simulated radio, the twin service's core, the
//! missions executor and fence, on one virtual clock in one thread). A
//! 120 s campaign takes seconds, not minutes, and the same seed gives the
//! same report.

use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::Mutex;
use std::time::Duration;

use shoal_proto::messages::MissionRequest;
use shoal_proto::{FishId, Keys};
use shoal_scenario::fleet::{Fleet, FleetSetup, Record};
use tokio_util::sync::CancellationToken;

use super::{finish_report, operate, print_report, Answer, Campaign, CampaignReport, Engine, Seen};

/// How long the virtual fleet waits for an answer before calling the
/// missions service silent (as the real campaign's query deadline).
const ANSWER_WITHIN: Duration = Duration::from_secs(5);

/// The most fish a virtual campaign takes (a crowded tank; the speed is
/// the limit, see BENCHMARKS.md).
const MAX_FISH: u8 = 100;

/// One campaign on the virtual fleet, printed as the real one prints it.
pub async fn missions_virtual(
    campaign: Campaign,
    shutdown: CancellationToken,
) -> anyhow::Result<()> {
    // The operator is driven on a thread of its own (its waits are virtual:
    // nothing there may block this runtime's).
    let (report, residuals) = tokio::task::block_in_place(|| {
        std::thread::scope(|scope| {
            scope
                .spawn(|| run(&campaign, &shutdown))
                .join()
                .unwrap_or_else(|_| Err(anyhow::anyhow!("the campaign's thread panicked")))
        })
    })?;
    print_report(&report, &campaign.tank, residuals)
}

/// One campaign per seed, `jobs` at a time, each report a JSON line on
/// stdout in the seeds' order (for `scripts/campaigns`).
pub fn missions_virtual_seeds(
    campaign: Campaign,
    seeds: &[u64],
    jobs: usize,
    shutdown: CancellationToken,
) -> anyhow::Result<()> {
    anyhow::ensure!(
        campaign.record.is_none(),
        "--record takes one --seed, not --seeds"
    );
    campaign.validate(MAX_FISH)?;
    let results: Vec<Mutex<Option<anyhow::Result<CampaignReport>>>> =
        seeds.iter().map(|_| Mutex::new(None)).collect();
    let next = AtomicUsize::new(0);
    std::thread::scope(|scope| {
        for _ in 0..jobs.clamp(1, 64).min(seeds.len().max(1)) {
            scope.spawn(|| loop {
                let i = next.fetch_add(1, Ordering::Relaxed);
                let Some(&seed) = seeds.get(i) else { break };
                let one = Campaign {
                    seed,
                    twin_params: campaign.twin_params.clone(),
                    record: None,
                    ..campaign
                };
                let r = run(&one, &shutdown).map(|(r, _)| r);
                eprintln!("seed {seed} done");
                *results[i].lock().unwrap_or_else(|p| p.into_inner()) = Some(r);
            });
        }
    });
    for r in results {
        match r.into_inner().unwrap_or_else(|p| p.into_inner()) {
            Some(Ok(report)) => println!("{}", serde_json::to_string(&report)?),
            Some(Err(e)) => return Err(e),
            None => anyhow::bail!("stopped before every seed was run"),
        }
    }
    Ok(())
}

/// The campaign on a fresh virtual fleet: its report, and the residuals
/// counted.
fn run(
    campaign: &Campaign,
    shutdown: &CancellationToken,
) -> anyhow::Result<(CampaignReport, usize)> {
    campaign.validate(MAX_FISH)?;
    let mut setup = FleetSetup::like_shoal_up(campaign.fish, campaign.seed);
    if let Some(p) = &campaign.twin_params {
        setup.twin_params = p.clone();
    }
    // The campaign's tank, the fish spread across its width as `shoal up`
    // spreads them.
    setup.tank = campaign.tank;
    for f in &mut setup.fish {
        (f.x_m, f.y_m) = shoal_sim::start_position(f.id.get(), campaign.fish, &campaign.tank);
    }
    let tank = setup.tank;
    let ids: Vec<FishId> = setup.fish.iter().map(|f| f.id).collect();
    let mut engine = VirtualFleet {
        fleet: Fleet::new(setup, true).map_err(|e| anyhow::anyhow!("{e}"))?,
        keys: Keys::default(),
        seen: Seen::default(),
        kept: campaign.record.as_ref().map(|_| Vec::new()),
    };
    // As the real campaign: the links come up and the twins start.
    engine.fleet.run_for(Duration::from_secs(3));
    engine.drain();
    let runtime = tokio::runtime::Builder::new_current_thread().build()?;
    let (report, op) = runtime.block_on(operate(
        &mut engine,
        &ids,
        &tank,
        campaign.mix,
        campaign.seconds,
        campaign.seed,
        shutdown,
    ))?;
    if let (Some(dir), Some(kept)) = (&campaign.record, &engine.kept) {
        let path = dir.join(format!("campaign-seed{}.mcap", campaign.seed));
        let written = shoal_scenario::log::write_mcap(kept, &path).map_err(anyhow::Error::msg)?;
        eprintln!(
            "recorded {} messages into {}",
            kept.len(),
            written.display()
        );
    }
    let residuals = engine.seen.residuals.len();
    let mut report = finish_report(&engine.seen, &tank, report, op);
    let m = &engine.fleet.measure;
    report.closest_fish_m = m.closest.map(|c| c.gap_m);
    report.fish_contact_frames = Some(m.fish_contact_frames);
    Ok((report, residuals))
}

/// The virtual fleet as the operator's engine. What the real campaign's
/// subscribers would hear is the fleet's log, fed to the same `Seen`.
struct VirtualFleet {
    fleet: Fleet,
    keys: Keys,
    seen: Seen,
    /// Everything, when the campaign is recorded.
    kept: Option<Vec<Record>>,
}

impl VirtualFleet {
    fn drain(&mut self) {
        for r in std::mem::take(&mut self.fleet.log) {
            if !r.raw {
                self.seen.on_sample(&self.keys, &r.key, &r.payload);
            }
            if let Some(k) = self.kept.as_mut() {
                k.push(r);
            }
        }
    }

    fn run_for(&mut self, d: Duration) {
        self.fleet.run_for(d);
        self.drain();
    }
}

impl Engine for VirtualFleet {
    fn elapsed(&self) -> Duration {
        self.fleet.t()
    }

    async fn sleep(&mut self, d: Duration) {
        self.run_for(d);
    }

    async fn ask(&mut self, fish: FishId, mission: MissionRequest) -> anyhow::Result<Answer> {
        let asked = self.fleet.ask(vec![fish], mission);
        let until = self.fleet.t() + ANSWER_WITHIN;
        loop {
            if let Some(answer) = self.fleet.answers.get(&asked) {
                let answer = match answer {
                    Ok(created) => Answer::Created(created.clone()),
                    Err(e) => Answer::Refused(
                        e.error.clone(),
                        e.instead.as_deref().map(|m| (*m, e.instead_after_s)),
                    ),
                };
                self.drain();
                return Ok(answer);
            }
            if self.fleet.t() >= until {
                return Ok(Answer::Unanswered);
            }
            self.run_for(Duration::from_millis(10));
        }
    }

    async fn estop_and_reset(&mut self) {
        self.fleet.estop("campaign");
        self.run_for(Duration::from_millis(500));
        self.fleet.release();
    }

    fn running(&self, fish: FishId) -> Option<&'static str> {
        self.seen.running(fish)
    }
}
