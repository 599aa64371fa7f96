//! The executor's rules, with plain values: no Zenoh, no clock, no fish.
//! Each test feeds it what the service would (submissions, poses, links, the
//! bridge's answers, control ticks at chosen times) and reads the effects.

use super::*;
use shoal_proto::messages::LinkCounters;
use shoal_proto::{Tank, TurnDirection};

fn fish(n: u8) -> FishId {
    FishId::new(n).expect("a valid fish id")
}

/// Two fish in the fleet, the fence off unless a test turns it on.
fn config() -> MissionsConfig {
    MissionsConfig {
        fleet: Some(vec![fish(1), fish(2)]),
        fence: false,
        ..MissionsConfig::default()
    }
}

fn executor_with(config: MissionsConfig) -> Executor {
    let mut ex = Executor::new(config, "abc".into(), EstopLatch::default());
    assert_eq!(
        ex.take_effects(),
        vec![Effect::PublishLatch(EstopLatch::default())],
        "a new executor says its latch"
    );
    ex
}

fn executor() -> Executor {
    executor_with(config())
}

fn swim(duration_s: f64) -> MissionRequest {
    MissionRequest::Swim {
        frequency_hz: 2.0,
        amplitude_deg: 30.0,
        bias_deg: 0.0,
        duration_s: Some(duration_s),
        distance_m: None,
    }
}

fn drive(bias_deg: f64) -> MissionRequest {
    MissionRequest::Drive {
        frequency_hz: 2.0,
        amplitude_deg: 30.0,
        bias_deg,
    }
}

fn submit(fish_ids: &[u8], mission: MissionRequest) -> MissionSubmit {
    MissionSubmit {
        fish: fish_ids.iter().map(|&n| fish(n)).collect(),
        mission,
    }
}

fn outcome(n: u8, state: CmdState) -> CmdOutcome {
    CmdOutcome {
        fish: fish(n),
        cmd_id: 1,
        state,
        code: None,
        attempts: 1,
        gait: Gait::Stop,
        error: (state != CmdState::Acked).then(|| "the fish said no".into()),
    }
}

fn seen(ex: &mut Executor, n: u8, x_m: f64, y_m: f64, now_s: f64) {
    ex.observed(
        &ObservedPose {
            fish: fish(n),
            t_s: now_s,
            x_m,
            y_m,
            heading_deg: 0.0,
            source: "test".into(),
            quality: None,
        },
        now_s,
    );
}

fn link(n: u8, state: LinkState) -> LinkStatus {
    LinkStatus {
        fish: fish(n),
        state,
        reason: (state == LinkState::Lost).then(|| "nothing heard for 1 s".into()),
        port: "/dev/pts/9".into(),
        counters: LinkCounters::default(),
        last_heard_s: None,
        last_hello_s: None,
        t_s: 0.0,
    }
}

fn commands(effects: &[Effect]) -> Vec<(String, FishId, Gait, bool)> {
    effects
        .iter()
        .filter_map(|e| match e {
            Effect::Command {
                mission,
                fish,
                gait,
                first,
            } => Some((mission.clone(), *fish, *gait, *first)),
            _ => None,
        })
        .collect()
}

fn published(effects: &[Effect]) -> Vec<Mission> {
    effects
        .iter()
        .filter_map(|e| match e {
            Effect::Publish(m) => Some(m.clone()),
            _ => None,
        })
        .collect()
}

/// The flights asked for: (ticket, fish and their poses).
fn flights_asked(effects: &[Effect]) -> Vec<(Ticket, FishPoses)> {
    effects
        .iter()
        .filter_map(|e| match e {
            Effect::Fly { ticket, fish, .. } => Some((*ticket, fish.clone())),
            _ => None,
        })
        .collect()
}

fn replies(effects: &[Effect]) -> Vec<(Ticket, Result<Vec<Mission>, MissionError>)> {
    effects
        .iter()
        .filter_map(|e| match e {
            Effect::Reply(t, r) => Some((*t, r.clone())),
            _ => None,
        })
        .collect()
}

/// Submit (fence off: it takes effect at once) and return the created missions.
fn start(ex: &mut Executor, fish_ids: &[u8], mission: MissionRequest, now_s: f64) -> Vec<Mission> {
    let admitted = ex
        .admit(submit(fish_ids, mission), now_s)
        .expect("admitted");
    let fx = ex.take_effects();
    assert!(flights_asked(&fx).is_empty(), "not judged: {fx:?}");
    let [(ticket, answer)] = replies(&fx).try_into().expect("one reply");
    assert_eq!(ticket, admitted);
    answer.expect("the missions")
}

/// Submit, and ack every first command: the missions are running.
fn run(ex: &mut Executor, fish_ids: &[u8], mission: MissionRequest, now_s: f64) -> Vec<Mission> {
    let created = start(ex, fish_ids, mission, now_s);
    for m in &created {
        ex.cmd_done(
            &m.id,
            true,
            Ok(outcome(m.fish.get(), CmdState::Acked)),
            now_s,
        );
    }
    ex.take_effects();
    created
}

fn state_of(ex: &Executor, id: &str) -> Mission {
    ex.list(None, None)
        .into_iter()
        .find(|m| m.id == id)
        .expect("the mission is listed")
}

#[test]
fn a_mission_is_journalled_before_its_fish_is_told_and_runs_once_acked() {
    let mut ex = executor();
    let admitted = ex.admit(submit(&[1], swim(2.0)), 100.0).unwrap();
    let fx = ex.take_effects();
    // Published queued, on disk, then the fish told, then the answer.
    let kinds: Vec<&str> = fx
        .iter()
        .map(|e| match e {
            Effect::Publish(_) => "publish",
            Effect::SaveJournal(_) => "journal",
            Effect::Command { .. } => "command",
            Effect::Reply(..) => "reply",
            Effect::Fly { .. } => "fly",
            Effect::PublishLatch(_) => "latch",
        })
        .collect();
    assert_eq!(kinds, ["publish", "journal", "command", "reply"]);
    let m = &published(&fx)[0];
    assert_eq!(
        (m.id.as_str(), m.state, m.created_s),
        ("mabc-1", MissionState::Queued, 100.0)
    );
    assert_eq!(
        commands(&fx),
        [(
            "mabc-1".into(),
            fish(1),
            Gait::Swim {
                frequency_hz: 2.0,
                amplitude_deg: 30.0,
                bias_deg: 0.0
            },
            true
        )]
    );
    assert_eq!(replies(&fx)[0].0, admitted);

    ex.cmd_done("mabc-1", true, Ok(outcome(1, CmdState::Acked)), 100.2);
    let running = published(&ex.take_effects());
    assert_eq!(running.len(), 1);
    assert_eq!(running[0].state, MissionState::Running);
    assert_eq!(running[0].started_s, Some(100.2));
}

#[test]
fn a_timed_swim_succeeds_on_time_and_stops_its_fish() {
    let mut ex = executor();
    let id = run(&mut ex, &[1], swim(2.0), 100.0)[0].id.clone();
    ex.tick(100.04); // the controller's clock starts at its first step
    assert!(commands(&ex.take_effects()).is_empty());
    ex.tick(101.9);
    assert!(commands(&ex.take_effects()).is_empty(), "still swimming");
    ex.tick(102.1);
    let fx = ex.take_effects();
    assert_eq!(published(&fx)[0].state, MissionState::Succeeded);
    assert_eq!(published(&fx)[0].ended_s, Some(102.1));
    assert_eq!(commands(&fx), [(id, fish(1), Gait::Stop, false)]);
}

#[test]
fn a_new_mission_replaces_the_running_one() {
    let mut ex = executor();
    let old = run(&mut ex, &[1], swim(10.0), 100.0)[0].id.clone();
    let turn = MissionRequest::Turn {
        direction: TurnDirection::Left,
        angle_deg: 90.0,
    };
    let new = start(&mut ex, &[1], turn, 101.0);
    let old = state_of(&ex, &old);
    assert_eq!(old.state, MissionState::Aborted);
    assert_eq!(
        old.reason,
        Some(format!("replaced by mission {}", new[0].id))
    );
    assert_eq!(state_of(&ex, &new[0].id).state, MissionState::Queued);
}

#[test]
fn a_lost_link_fails_the_mission_and_stops_the_fish() {
    let mut ex = executor();
    let id = run(&mut ex, &[1], swim(10.0), 100.0)[0].id.clone();
    ex.link(link(1, LinkState::Up));
    ex.tick(100.1);
    assert!(published(&ex.take_effects()).is_empty());
    ex.link(link(1, LinkState::Lost));
    ex.tick(100.2);
    let fx = ex.take_effects();
    let m = &published(&fx)[0];
    assert_eq!(m.state, MissionState::Failed);
    assert_eq!(
        m.reason.as_deref(),
        Some("link to fish 1 lost: nothing heard for 1 s")
    );
    assert_eq!(commands(&fx), [(id, fish(1), Gait::Stop, false)]);
}

#[test]
fn a_fish_that_reboots_mid_mission_fails_it_and_is_told_to_stop() {
    let mut ex = executor();
    let mut up = link(1, LinkState::Up);
    // The hello of its boot, heard before the mission started, but reported
    // after it (the link status comes once a second).
    up.last_hello_s = Some(99.0);
    let id = run(&mut ex, &[1], swim(10.0), 100.0)[0].id.clone();
    ex.link(up.clone());
    ex.tick(100.1);
    assert!(
        published(&ex.take_effects()).is_empty(),
        "an old hello: nothing new"
    );
    up.last_hello_s = Some(100.15);
    ex.link(up.clone());
    ex.tick(100.2);
    let fx = ex.take_effects();
    let m = &published(&fx)[0];
    assert_eq!(m.state, MissionState::Failed);
    assert!(
        m.reason
            .as_deref()
            .unwrap()
            .contains("fish 1 restarted mid-mission"),
        "{m:?}"
    );
    assert_eq!(commands(&fx), [(id, fish(1), Gait::Stop, false)]);

    // A mission started after the hello runs; a restarted bridge that has
    // heard no hello yet does not make the executor forget the last one.
    let id = run(&mut ex, &[1], swim(10.0), 101.0)[0].id.clone();
    up.last_hello_s = None;
    ex.link(up.clone());
    ex.tick(101.1);
    assert_eq!(state_of(&ex, &id).state, MissionState::Running);
    up.last_hello_s = Some(101.5);
    ex.link(up);
    ex.tick(101.6);
    assert_eq!(state_of(&ex, &id).state, MissionState::Failed);
}

#[test]
fn the_geofence_fails_a_swim_that_leaves_the_tank_area_but_not_a_stop() {
    let mut ex = executor();
    let id = run(&mut ex, &[1], swim(10.0), 100.0)[0].id.clone();
    seen(&mut ex, 1, 1.0, 0.5, 100.1);
    ex.tick(100.1);
    assert!(published(&ex.take_effects()).is_empty());
    // 1 cm from the far wall: 2 cm beyond the 3 cm margin.
    seen(&mut ex, 1, 1.99, 0.5, 100.2);
    ex.tick(100.2);
    let fx = ex.take_effects();
    let m = &published(&fx)[0];
    assert_eq!(m.state, MissionState::Failed);
    assert!(
        m.reason
            .as_deref()
            .unwrap()
            .starts_with("geofence: fish 1 at (1.99, 0.50) m"),
        "{:?}",
        m.reason
    );
    assert_eq!(commands(&fx), [(id, fish(1), Gait::Stop, false)]);

    // A stop of a fish coasting there is what the geofence would do anyway.
    let stop = run(&mut ex, &[1], MissionRequest::Stop, 100.3)[0]
        .id
        .clone();
    ex.tick(100.3);
    assert_eq!(state_of(&ex, &stop).state, MissionState::Succeeded);
}

#[test]
fn a_stale_pose_is_not_steered_on() {
    let goto = MissionRequest::Goto { x_m: 1.5, y_m: 0.5 };
    // Fresh: the goto steers at once.
    let mut ex = executor();
    seen(&mut ex, 1, 0.5, 0.5, 100.0);
    run(&mut ex, &[1], goto, 100.0);
    ex.tick(100.1);
    assert_eq!(
        commands(&ex.take_effects()).len(),
        1,
        "a fresh pose is steered on"
    );
    // 0.7 s old (the limit is 0.6 s): no pose, nothing to do.
    let mut ex = executor();
    seen(&mut ex, 1, 0.5, 0.5, 100.0);
    run(&mut ex, &[1], goto, 100.0);
    ex.tick(100.7);
    assert!(
        commands(&ex.take_effects()).is_empty(),
        "a stale pose is not"
    );
}

#[test]
fn an_estop_aborts_everything_latches_and_refuses_all_but_a_stop() {
    let mut ex = executor();
    let ids: Vec<String> = run(&mut ex, &[1, 2], swim(10.0), 100.0)
        .into_iter()
        .map(|m| m.id)
        .collect();
    ex.estop(
        Estop {
            source: "dashboard".into(),
            reason: Some("hand in the tank".into()),
        },
        100.5,
    );
    let fx = ex.take_effects();
    let latch = EstopLatch {
        latched: true,
        source: Some("dashboard".into()),
        reason: Some("hand in the tank".into()),
        since_s: Some(100.5),
    };
    assert!(fx.contains(&Effect::PublishLatch(latch.clone())));
    for id in &ids {
        let m = state_of(&ex, id);
        assert_eq!(m.state, MissionState::Aborted);
        assert_eq!(m.reason.as_deref(), Some("e-stop (dashboard)"));
    }
    // The bridges stop the fish on the e-stop themselves.
    assert!(commands(&fx).is_empty());

    let refused = ex.admit(submit(&[1], swim(1.0)), 101.0).unwrap_err();
    assert_eq!(refused.status, 409);
    assert!(refused
        .error
        .contains("e-stopped (dashboard \"hand in the tank\")"));
    start(&mut ex, &[1], MissionRequest::Stop, 101.0);

    assert_eq!(ex.reset_estop(), latch);
    assert!(ex
        .take_effects()
        .contains(&Effect::PublishLatch(EstopLatch::default())));
    start(&mut ex, &[1], swim(1.0), 102.0);
}

#[test]
fn an_abort_stops_the_fish_and_a_finished_mission_stays_as_it_ended() {
    let mut ex = executor();
    let id = run(&mut ex, &[1], swim(10.0), 100.0)[0].id.clone();
    let m = ex.abort(&id, 101.0).unwrap();
    assert_eq!(m.state, MissionState::Aborted);
    assert_eq!(m.reason.as_deref(), Some("aborted by the operator"));
    assert_eq!(
        commands(&ex.take_effects()),
        [(id.clone(), fish(1), Gait::Stop, false)]
    );
    assert_eq!(ex.abort(&id, 102.0).unwrap(), m);
    assert!(ex.take_effects().is_empty());
    assert_eq!(ex.abort("m-nope", 102.0).unwrap_err().status, 404);
}

#[test]
fn a_restart_fails_what_a_crash_left_running_and_new_ids_go_on() {
    let mut ex = executor();
    let old = |id: &str, state| Mission {
        id: id.into(),
        fish: fish(2),
        request: swim(10.0),
        state,
        reason: None,
        created_s: 50.0,
        started_s: Some(50.1),
        ended_s: None,
        group: None,
        plan: None,
        replans: 0,
    };
    ex.recover(
        vec![
            old("mabc-3", MissionState::Succeeded),
            old("mabc-7", MissionState::Running),
        ],
        100.0,
    );
    let fx = ex.take_effects();
    let failed = published(&fx);
    assert_eq!(failed.len(), 1);
    assert_eq!(
        (failed[0].id.as_str(), failed[0].state),
        ("mabc-7", MissionState::Failed)
    );
    assert!(failed[0]
        .reason
        .as_deref()
        .unwrap()
        .contains("restarted while this mission was running"));
    assert_eq!(
        commands(&fx),
        [("mabc-7".into(), fish(2), Gait::Stop, false)]
    );
    assert!(matches!(fx.last(), Some(Effect::SaveJournal(list)) if list.len() == 2));
    // The stop's outcome is only logged: the mission stays failed.
    ex.cmd_done("mabc-7", false, Ok(outcome(2, CmdState::Acked)), 100.1);
    assert!(ex.take_effects().is_empty());
    assert_eq!(start(&mut ex, &[1], swim(1.0), 101.0)[0].id, "mabc-8");
}

#[test]
fn the_bridges_answers_decide_a_missions_fate() {
    let mut ex = executor();
    // Superseded by a newer command: not a failure.
    let id = start(&mut ex, &[1], swim(10.0), 100.0)[0].id.clone();
    ex.cmd_done(&id, true, Ok(outcome(1, CmdState::Superseded)), 100.1);
    assert!(ex.take_effects().is_empty());
    assert_eq!(state_of(&ex, &id).state, MissionState::Queued);
    // Refused by the fish: failed, saying so.
    ex.cmd_done(&id, true, Ok(outcome(1, CmdState::Refused)), 100.2);
    let m = state_of(&ex, &id);
    assert_eq!(m.state, MissionState::Failed);
    assert_eq!(
        m.reason.as_deref(),
        Some("the fish did not take the command: the fish said no")
    );
    // No bridge: failed with the reason.
    let id = start(&mut ex, &[2], swim(10.0), 101.0)[0].id.clone();
    ex.cmd_done(&id, true, Err("no bridge answered".into()), 109.0);
    assert_eq!(
        state_of(&ex, &id).reason.as_deref(),
        Some("no bridge answered")
    );
    // A late answer for a finished mission changes nothing.
    ex.take_effects();
    ex.cmd_done(&id, true, Ok(outcome(2, CmdState::Acked)), 110.0);
    assert!(ex.take_effects().is_empty());
    assert_eq!(state_of(&ex, &id).state, MissionState::Failed);
}

#[test]
fn unknown_repeated_and_missing_fish_and_bad_values_are_refused_by_name() {
    let mut ex = executor();
    let e = ex.admit(submit(&[3], swim(1.0)), 100.0).unwrap_err();
    assert_eq!((e.status, e.field.as_deref()), (404, Some("fish")));
    assert!(e.error.contains("fish 3 is unknown"));
    let e = ex.admit(submit(&[1, 1], swim(1.0)), 100.0).unwrap_err();
    assert_eq!(
        (e.status, e.error.as_str()),
        (400, "fish 1 is listed twice")
    );
    let e = ex.admit(submit(&[], swim(1.0)), 100.0).unwrap_err();
    assert_eq!(e.status, 400);
    let e = ex
        .admit(
            submit(
                &[1],
                MissionRequest::Swim {
                    frequency_hz: 9.0,
                    amplitude_deg: 30.0,
                    bias_deg: 0.0,
                    duration_s: Some(1.0),
                    distance_m: None,
                },
            ),
            100.0,
        )
        .unwrap_err();
    assert_eq!((e.status, e.field.as_deref()), (400, Some("frequency_hz")));
    assert!(ex.take_effects().is_empty(), "a refusal changes nothing");
    // With no fixed fleet, a fish is known once its bridge has reported it.
    let mut ex = executor_with(MissionsConfig {
        fleet: None,
        ..config()
    });
    assert_eq!(
        ex.admit(submit(&[2], swim(1.0)), 100.0).unwrap_err().status,
        404
    );
    ex.link(link(2, LinkState::Up));
    start(&mut ex, &[2], swim(1.0), 100.0);
}

fn fenced_config() -> MissionsConfig {
    MissionsConfig {
        fence: true,
        ..config()
    }
}

fn flight(verdict: FenceVerdict) -> Option<Flight> {
    Some(Flight {
        verdict,
        plan: None,
        planned: Envelope::default(),
    })
}

#[test]
fn the_fence_is_asked_with_each_fishs_fresh_pose() {
    let mut ex = executor_with(fenced_config());
    seen(&mut ex, 1, 0.5, 0.5, 100.0);
    seen(&mut ex, 2, 1.5, 0.5, 99.0); // stale by 100.0
    let ticket = ex.admit(submit(&[1, 2], swim(5.0)), 100.0).unwrap();
    let fx = ex.take_effects();
    let [(asked, fish_asked)] = flights_asked(&fx).try_into().expect("flown once");
    assert_eq!(asked, ticket);
    assert_eq!(fish_asked.len(), 2);
    assert_eq!(fish_asked[0].0, fish(1));
    assert_eq!(fish_asked[0].1.map(|p| (p.x_m, p.y_m)), Some((0.5, 0.5)));
    assert_eq!(fish_asked[1], (fish(2), None));
    assert_eq!(
        fx.len(),
        1,
        "nothing else happens before the verdict: {fx:?}"
    );
    // A stop is never judged (here it waits for the swim before it).
    ex.admit(submit(&[1], MissionRequest::Stop), 100.0).unwrap();
    assert!(flights_asked(&ex.take_effects()).is_empty());
}

#[test]
fn a_swim_the_fence_cut_short_runs_the_shorter_time_and_says_so() {
    let mut ex = executor_with(fenced_config());
    let t = ex.admit(submit(&[1], swim(10.0)), 100.0).unwrap();
    let cut = FenceVerdict::CutShort {
        duration_s: 3.0,
        reason: "its coast would reach the wall".into(),
    };
    ex.fenced(t, Ok(vec![flight(cut)]), 100.05);
    let fx = ex.take_effects();
    let created = replies(&fx)[0].1.clone().unwrap();
    // The mission says what was asked; it runs what fits.
    assert_eq!(created[0].request, swim(10.0));
    let id = created[0].id.clone();
    ex.cmd_done(&id, true, Ok(outcome(1, CmdState::Acked)), 100.1);
    ex.tick(100.1);
    ex.tick(103.0);
    assert_eq!(state_of(&ex, &id).state, MissionState::Running);
    ex.tick(103.2);
    let m = state_of(&ex, &id);
    assert_eq!(m.state, MissionState::Succeeded);
    assert_eq!(
        m.reason.as_deref(),
        Some("fish 1: its coast would reach the wall")
    );
}

#[test]
fn a_refusal_by_the_fence_is_a_409_with_its_advice_and_nothing_moves() {
    let mut ex = executor_with(fenced_config());
    let turn = MissionRequest::Turn {
        direction: TurnDirection::Right,
        angle_deg: 90.0,
    };
    let t = ex.admit(submit(&[1], turn), 100.0).unwrap();
    let instead = MissionRequest::Turn {
        direction: TurnDirection::Left,
        angle_deg: 90.0,
    };
    let refused = FenceVerdict::Refused {
        reason: "the head would reach the wall".into(),
        advice: Some("turn left instead".into()),
        instead: Some(instead),
        instead_after_s: Some(3.0),
    };
    ex.fenced(t, Ok(vec![flight(refused)]), 100.05);
    let fx = ex.take_effects();
    let e = replies(&fx)[0].1.clone().unwrap_err();
    assert_eq!(
        (e.status, e.instead, e.instead_after_s),
        (409, Some(Box::new(instead)), Some(3.0))
    );
    let tank = Tank::default();
    assert_eq!(
        e.error,
        format!(
            "fish 1: the head would reach the wall (the tank is {} x {} m, margin {} m); turn left instead",
            tank.length_m, tank.width_m, tank.margin_m
        )
    );
    assert!(commands(&fx).is_empty() && published(&fx).is_empty());
    assert!(ex.list(None, None).is_empty());
}

#[test]
fn submissions_for_a_fish_take_effect_in_the_order_they_came() {
    let mut ex = executor_with(fenced_config());
    let swim1 = ex.admit(submit(&[1], swim(10.0)), 100.0).unwrap();
    // A stop for the same fish is not judged, but waits for the swim before it.
    let stop1 = ex
        .admit(submit(&[1], MissionRequest::Stop), 100.01)
        .unwrap();
    let fx = ex.take_effects();
    assert!(replies(&fx).is_empty());
    assert_eq!(flights_asked(&fx).len(), 1, "only the swim is flown");
    // Another fish does not wait.
    let swim2 = ex.admit(submit(&[2], swim(10.0)), 100.02).unwrap();
    ex.fenced(swim2, Ok(vec![flight(FenceVerdict::Fits)]), 100.03);
    let fx = ex.take_effects();
    assert_eq!(
        replies(&fx).iter().map(|r| r.0).collect::<Vec<_>>(),
        [swim2]
    );
    // The swim's slow prediction comes: the swim, then the stop.
    ex.fenced(swim1, Ok(vec![flight(FenceVerdict::Fits)]), 100.8);
    let fx = ex.take_effects();
    let answered: Vec<Ticket> = replies(&fx).iter().map(|r| r.0).collect();
    assert_eq!(answered, [swim1, stop1]);
    let fish1 = ex.list(Some(fish(1)), None);
    assert_eq!(
        fish1[0].state,
        MissionState::Aborted,
        "the swim was replaced"
    );
    assert_eq!(fish1[1].request, MissionRequest::Stop);
    assert_eq!(fish1[1].state, MissionState::Queued);
}

#[test]
fn a_submission_waiting_for_another_of_its_fish_is_flown_only_after_it() {
    let mut ex = executor_with(fenced_config());
    seen(&mut ex, 1, 0.5, 0.5, 100.0);
    let swim1 = ex.admit(submit(&[1], swim(10.0)), 100.0).unwrap();
    let turn = MissionRequest::Turn {
        direction: TurnDirection::Left,
        angle_deg: 45.0,
    };
    let turn1 = ex.admit(submit(&[1], turn), 100.05).unwrap();
    let fx = ex.take_effects();
    let asked: Vec<Ticket> = flights_asked(&fx).iter().map(|a| a.0).collect();
    assert_eq!(asked, [swim1], "the turn waits, unflown");
    // The swim takes effect 0.7 s later; the fish has moved: the turn is
    // flown now, from where the fish is now.
    seen(&mut ex, 1, 0.8, 0.5, 100.7);
    ex.fenced(swim1, Ok(vec![flight(FenceVerdict::Fits)]), 100.75);
    let fx = ex.take_effects();
    assert_eq!(
        replies(&fx).iter().map(|r| r.0).collect::<Vec<_>>(),
        [swim1]
    );
    let [(t, fish_asked)] = flights_asked(&fx).try_into().expect("the turn flown");
    assert_eq!(t, turn1);
    assert_eq!(fish_asked[0].1.map(|p| p.x_m), Some(0.8));
}

#[test]
fn an_estop_while_the_fence_flies_refuses_the_submission_even_after_a_reset() {
    let mut ex = executor_with(fenced_config());
    let t = ex.admit(submit(&[1], swim(10.0)), 100.0).unwrap();
    ex.take_effects();
    ex.estop(
        Estop {
            source: "test".into(),
            reason: None,
        },
        100.1,
    );
    // Refused at once, not when its prediction comes.
    let fx = ex.take_effects();
    let [(ticket, answer)] = replies(&fx).try_into().expect("answered");
    assert_eq!(ticket, t);
    let e = answer.unwrap_err();
    assert_eq!(e.status, 409);
    assert!(
        e.error
            .contains("e-stop (test) while this mission was being judged"),
        "{e:?}"
    );
    // The operator resets before the prediction comes: it still does not start.
    ex.reset_estop();
    ex.fenced(t, Ok(vec![flight(FenceVerdict::Fits)]), 100.5);
    let fx = ex.take_effects();
    assert!(
        commands(&fx).is_empty() && replies(&fx).is_empty(),
        "{fx:?}"
    );
    assert!(ex.list(None, None).is_empty());
}

#[test]
fn a_drive_renews_the_running_drive_in_place() {
    let mut ex = executor();
    let m = run(&mut ex, &[1], drive(0.0), 100.0)[0].clone();
    let renewed = start(&mut ex, &[1], drive(10.0), 100.5);
    assert_eq!(renewed[0].id, m.id, "the same mission");
    assert_eq!(renewed[0].request, drive(10.0));
    // Renewing with the same parameters sends nothing.
    ex.admit(submit(&[1], drive(10.0)), 100.9).unwrap();
    assert!(commands(&ex.take_effects()).is_empty());
    // Without renewal the lease runs out and the fish is stopped.
    ex.tick(101.0);
    ex.tick(110.0);
    assert_eq!(state_of(&ex, &m.id).state, MissionState::Succeeded);
}

#[test]
fn the_journal_is_written_once_a_tick_and_again_after_a_failure() {
    let mut ex = executor();
    run(&mut ex, &[1, 2], swim(10.0), 100.0);
    ex.tick(100.1);
    let writes = |fx: Vec<Effect>| {
        fx.iter()
            .filter(|e| matches!(e, Effect::SaveJournal(_)))
            .count()
    };
    assert_eq!(writes(ex.take_effects()), 1, "the acks' changes");
    ex.tick(100.2);
    assert_eq!(writes(ex.take_effects()), 0, "nothing changed");
    ex.journal_failed();
    ex.tick(100.3);
    assert_eq!(writes(ex.take_effects()), 1, "tried again");
}

#[test]
fn finished_missions_beyond_the_history_are_forgotten() {
    let mut ex = executor_with(MissionsConfig {
        history: 3,
        ..config()
    });
    let mut ids = Vec::new();
    for i in 0..5 {
        let t = 100.0 + i as f64;
        ids.push(run(&mut ex, &[1], MissionRequest::Stop, t)[0].id.clone());
        ex.tick(t + 0.1);
    }
    let kept: Vec<String> = ex.list(None, None).into_iter().map(|m| m.id).collect();
    assert_eq!(
        kept,
        ids[2..].to_vec(),
        "the last three, the oldest gone first"
    );
}

#[test]
fn shutting_down_aborts_what_runs_and_answers_what_waits() {
    let mut ex = executor_with(fenced_config());
    let running = run(&mut ex, &[2], MissionRequest::Stop, 100.0)[0]
        .id
        .clone();
    let t = ex.admit(submit(&[1], swim(5.0)), 100.0).unwrap();
    ex.shut_down(100.5);
    let fx = ex.take_effects();
    let m = state_of(&ex, &running);
    assert_eq!(m.state, MissionState::Aborted);
    assert_eq!(m.reason.as_deref(), Some("the missions service stopped"));
    assert!(
        commands(&fx).is_empty(),
        "a stopping service does not touch the fleet"
    );
    let [(ticket, answer)] = replies(&fx).try_into().unwrap();
    assert_eq!((ticket, answer.unwrap_err().status), (t, 503));
    assert!(matches!(fx.last(), Some(Effect::SaveJournal(_))));
}

#[test]
fn the_geofence_lets_a_fish_in_the_margin_come_back_but_not_go_further() {
    let tank = Tank::default();
    // Inside the 0.03 m margin rectangle: negative.
    assert!(tank.beyond_margin(1.0, 0.5) < 0.0);
    // 1 cm from the end wall: 2 cm beyond the margin.
    assert!((tank.beyond_margin(1.99, 0.5) - 0.02).abs() < 1e-12);
    let inside = Envelope::default();
    // Started and planned inside: leaving the rectangle at all breaks it.
    assert!(!geofence_broken(0.0, inside, -0.01));
    assert!(geofence_broken(0.0, inside, 0.001));
    // Started 2 cm into the margin: back in, or brushing as close, is fine;
    // 2 cm further out than that is not.
    let start = tank.beyond_margin(1.99, 0.5);
    assert!(!geofence_broken(
        start,
        inside,
        tank.beyond_margin(1.5, 0.5)
    ));
    assert!(!geofence_broken(start, inside, start + 0.015));
    assert!(geofence_broken(start, inside, start + 0.025));
}

#[test]
fn the_geofence_allows_what_the_fence_accepted_and_no_more() {
    // A way back from a wall the fence let brush it (O' planned 2.5 cm
    // into the margin) is not failed for doing so; 2 cm beyond the plan is.
    let brushing = Envelope {
        beyond_m: 0.025,
        touches_a_wall: true,
    };
    assert!(!geofence_broken(0.0, brushing, 0.03));
    assert!(geofence_broken(0.0, brushing, 0.05));
    // Planned to brush a wall with O' just inside the rectangle: the fish's
    // O' may reach it millimetres further (the twin is not the fish), not
    // 2 cm further.
    let just_inside = Envelope {
        beyond_m: 0.0,
        touches_a_wall: true,
    };
    assert!(!geofence_broken(0.0, just_inside, 0.005));
    assert!(geofence_broken(0.0, just_inside, 0.025));
    // Touching no wall and planned inside: any step out breaks it.
    assert!(geofence_broken(0.0, Envelope::default(), 0.005));
}

/// A mission the planner planned runs its plan: the plan's first gait is
/// the first command, each step in turn, and the mission carries the plan
/// (the 202's answer, the journal, Zenoh) and succeeds once the last step
/// (a glide) has the fish slowed.
#[test]
fn a_planned_mission_runs_its_plan_and_carries_it() {
    use shoal_proto::messages::{PathPoint, Plan, PlanStep};
    let mut ex = executor_with(fenced_config());
    let turn = MissionRequest::Turn {
        direction: TurnDirection::Left,
        angle_deg: 20.0,
    };
    let hold = Gait::Servo { servo_deg: 30.0 };
    let end = PathPoint {
        t_s: 3.0,
        x_m: 0.5,
        y_m: 0.5,
        mean_heading_deg: 20.0,
        speed_m_s: 0.0,
    };
    let plan = Plan {
        steps: vec![
            PlanStep::Gait {
                gait: hold,
                duration_s: 1.0,
            },
            PlanStep::Glide {
                below_m_s: 0.02,
                max_s: 2.0,
            },
        ],
        path: vec![end],
        end,
        steps_end_s: 3.0,
        candidates: 2,
        why: "a test plan".into(),
    };
    seen(&mut ex, 1, 0.5, 0.5, 100.0);
    let t = ex.admit(submit(&[1], turn), 100.0).unwrap();
    ex.take_effects();
    ex.fenced(
        t,
        Ok(vec![Some(Flight {
            verdict: FenceVerdict::Fits,
            plan: Some(plan.clone()),
            planned: Envelope::default(),
        })]),
        100.05,
    );
    let fx = ex.take_effects();
    let created = replies(&fx)[0].1.clone().unwrap();
    assert_eq!(created[0].plan.as_ref(), Some(&plan));
    assert_eq!(created[0].request, turn, "it says what was asked");
    let first = commands(&fx);
    assert_eq!(first.len(), 1);
    assert_eq!(first[0].2, hold, "the plan's first gait goes out first");
    let id = created[0].id.clone();
    ex.cmd_done(&id, true, Ok(outcome(1, CmdState::Acked)), 100.1);
    // The hold runs its second, then the glide: the tail straight.
    let mut sent = Vec::new();
    let mut now = 100.1;
    while now < 104.5 {
        seen(&mut ex, 1, 0.5, 0.5, now);
        ex.tick(now);
        sent.extend(commands(&ex.take_effects()).into_iter().map(|c| c.2));
        now += 0.04;
    }
    assert_eq!(sent.first(), Some(&Gait::Stop), "{sent:?}");
    let m = state_of(&ex, &id);
    // At rest (the pose does not move): the glide ends after its second of
    // speed, and the mission with it.
    assert_eq!(m.state, MissionState::Succeeded, "{m:?}");
    assert!(m.ended_s.unwrap() >= 102.1, "{m:?}");
}

/// A fish that parts from its plan by more than the tolerance is planned
/// again from where it is: the mission runs the new plan and counts it.
#[test]
fn a_fish_that_parts_from_its_plan_is_planned_again() {
    use shoal_proto::messages::{PathPoint, Plan, PlanStep};
    let mut ex = executor_with(fenced_config());
    let goto = MissionRequest::Goto { x_m: 1.5, y_m: 0.5 };
    let at = |t_s: f64, x_m: f64| PathPoint {
        t_s,
        x_m,
        y_m: 0.5,
        mean_heading_deg: 0.0,
        speed_m_s: 0.1,
    };
    let plan = |steps: Vec<PlanStep>| Plan {
        steps,
        path: vec![at(0.0, 0.5), at(10.0, 1.5)],
        end: at(10.0, 1.5),
        steps_end_s: 10.0,
        candidates: 1,
        why: "a test plan".into(),
    };
    let first = plan(vec![PlanStep::Mission { mission: goto }]);
    seen(&mut ex, 1, 0.5, 0.5, 100.0);
    let t = ex.admit(submit(&[1], goto), 100.0).unwrap();
    ex.take_effects();
    let fits = |p: Plan| {
        Ok(vec![Some(Flight {
            verdict: FenceVerdict::Fits,
            plan: Some(p),
            planned: Envelope::default(),
        })])
    };
    ex.fenced(t, fits(first), 100.0);
    let id = replies(&ex.take_effects())[0].1.clone().unwrap()[0]
        .id
        .clone();
    ex.cmd_done(&id, true, Ok(outcome(1, CmdState::Acked)), 100.0);
    // On its plan (0.1 m/s along y = 0.5): nothing asked.
    for i in 0..25 {
        let now = 100.0 + 0.04 * f64::from(i);
        seen(&mut ex, 1, 0.5 + 0.1 * (now - 100.0), 0.5, now);
        ex.tick(now);
    }
    assert!(flights_asked(&ex.take_effects()).is_empty());
    // Pushed 0.15 m off it: planned again, from where it is.
    seen(&mut ex, 1, 0.6, 0.65, 101.04);
    ex.tick(101.04);
    let fx = ex.take_effects();
    let [(again, fish_asked)] = flights_asked(&fx).try_into().expect("one re-plan");
    assert_eq!(fish_asked[0].1.map(|p| (p.x_m, p.y_m)), Some((0.6, 0.65)));
    // Asked once while it waits for the answer.
    seen(&mut ex, 1, 0.6, 0.66, 101.08);
    ex.tick(101.08);
    assert!(flights_asked(&ex.take_effects()).is_empty());
    let hold = Gait::Servo { servo_deg: -20.0 };
    let second = plan(vec![
        PlanStep::Gait {
            gait: hold,
            duration_s: 1.0,
        },
        PlanStep::Mission { mission: goto },
    ]);
    ex.fenced(again, fits(second.clone()), 101.1);
    let fx = ex.take_effects();
    assert_eq!(
        commands(&fx)[0].2,
        hold,
        "the new plan's first gait at once"
    );
    let m = state_of(&ex, &id);
    assert_eq!(m.replans, 1);
    assert_eq!(m.plan, Some(second));
    assert_eq!(m.state, MissionState::Running);
}

/// The fence's question for a new mission carries every other fish's
/// reservation: a fish running a plan is reserved along its plan from now on
/// (the part behind it dropped), a fish without a mission where it rests;
/// the fish asked about is not in it.
#[test]
fn a_new_mission_is_planned_clear_of_the_other_fishs_plans_and_of_fish_at_rest() {
    use shoal_proto::messages::{PathPoint, Plan, PlanStep};
    let mut ex = executor_with(fenced_config());
    let point = |t_s: f64, x_m: f64| PathPoint {
        t_s,
        x_m,
        y_m: 0.3,
        mean_heading_deg: 0.0,
        speed_m_s: 0.1,
    };
    let plan = Plan {
        steps: vec![PlanStep::Mission { mission: swim(2.0) }],
        path: (0..=10)
            .map(|i| point(i as f64 * 0.2, 0.5 + 0.02 * i as f64))
            .collect(),
        end: point(2.0, 0.7),
        steps_end_s: 2.0,
        candidates: 1,
        why: "as asked".into(),
    };
    for n in 1..=3 {
        seen(&mut ex, n, 0.3 * f64::from(n), 0.6, 100.0);
    }
    let t = ex.admit(submit(&[2], swim(2.0)), 100.0).unwrap();
    ex.take_effects();
    ex.fenced(
        t,
        Ok(vec![Some(Flight {
            verdict: FenceVerdict::Fits,
            plan: Some(plan),
            planned: Envelope::default(),
        })]),
        100.0,
    );
    let id = replies(&ex.take_effects())[0].1.clone().unwrap()[0]
        .id
        .clone();
    ex.cmd_done(&id, true, Ok(outcome(1, CmdState::Acked)), 100.0);
    ex.tick(100.0); // the plan's time 0
    for n in 1..=3 {
        seen(&mut ex, n, 0.3 * f64::from(n), 0.6, 101.0);
    }
    ex.take_effects();
    ex.admit(submit(&[1], swim(1.0)), 101.0).unwrap();
    let avoid = ex
        .take_effects()
        .into_iter()
        .find_map(|e| match e {
            Effect::Fly { avoid, .. } => Some(avoid),
            _ => None,
        })
        .expect("the new mission is flown");
    let of = |n: u8| avoid.iter().find(|r| r.fish == fish(n));
    assert!(of(1).is_none(), "not itself: {avoid:?}");
    let running = of(2).expect("fish 2's plan");
    // 1 s into its plan: from the point it is at (or just past) on, times
    // from now: at 0 s it is at (0.6, 0.3), its rest point 1 s later.
    assert!(
        running.path[0].t_s <= 0.0 && running.path.len() <= 7,
        "{running:?}"
    );
    let now = running
        .path
        .iter()
        .find(|p| p.t_s.abs() < 1e-9)
        .expect("a point now");
    assert!((now.x_m - 0.6).abs() < 1e-9, "{now:?}");
    let last = running.path.last().unwrap();
    assert!((last.t_s - 1.0).abs() < 1e-9 && (last.x_m - 0.7).abs() < 1e-9);
    let resting = of(3).expect("fish 3 at rest");
    assert_eq!(resting.path.len(), 1);
    assert!((resting.path[0].x_m - 0.9).abs() < 1e-9, "{resting:?}");
}

/// A fish with no plan (after a stop, a failed mission) is reserved gliding
/// on along its heading as the twin's quadratic drag slows it: a 0.2 m/s fish
/// ~0.7 m further on by the time it is down to 0.02 m/s; a still one where
/// it is.
#[test]
fn a_fish_without_a_plan_is_reserved_gliding_on_to_rest() {
    let p = pose(0.5, 0.5, 90.0);
    let r = super::gliding(fish(4), p, 90.0, 0.2);
    let last = r.path.last().unwrap();
    assert!((last.y_m - 0.5 - 0.69).abs() < 0.02, "{last:?}");
    assert!((last.x_m - 0.5).abs() < 1e-9);
    assert!(
        (last.t_s - 13.5).abs() < 0.1 && last.speed_m_s < 0.021,
        "{last:?}"
    );
    assert!(r.path.windows(2).all(|w| w[1].t_s > w[0].t_s));
    let still = super::gliding(fish(4), p, 90.0, 0.01);
    assert_eq!(still.path.len(), 1);
}
