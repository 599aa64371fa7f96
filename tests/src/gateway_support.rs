//! Support for the gateway's read-path tests: synthetic samples exactly as a
//! bridge or the twin service would publish them, so the values the gateway reads
//! back are known. (Tests of the mission routes and the dashboard run the real
//! bridge, twin and missions services: see `Rig`.)

use shoal_proto::messages::{LinkState, LinkStatus, TwinSnapshot, TwinSource};
use shoal_proto::FishId;
use zenoh::bytes::Encoding;
use zenoh::Session;

pub use shoal_proto::now_s;

/// A plausible twin state of a fish at rest at (x, y), heading `heading_deg`.
pub fn twin_snapshot(id: u8, x_m: f64, y_m: f64, heading_deg: f64) -> TwinSnapshot {
    let (s, c) = heading_deg.to_radians().sin_cos();
    // Nose ahead of the head, then 11 points back along the body: 310 mm in all.
    let mut midline = vec![[x_m + 0.12 * c, y_m + 0.12 * s]];
    for i in 0..10 {
        let d = 0.019 * i as f64;
        midline.push([x_m - d * c, y_m - d * s]);
    }
    TwinSnapshot {
        fish: FishId::new(id).unwrap(),
        t_s: 1.0,
        tick: 50,
        x_m,
        y_m,
        heading_deg,
        speed_m_s: 0.0,
        speed_bl_s: 0.0,
        yaw_rate_deg_s: 0.0,
        servo_deg: 0.0,
        phi_deg: 0.0,
        theta_deg: [0.0; 3],
        midline_m: midline,
        strouhal: 0.0,
        reynolds: 0.0,
        froude_efficiency: 0.0,
        tail_amplitude_pp_m: 0.0,
        source: TwinSource::Confirmed,
        estimate: None,
        moment: None,
    }
}

/// A link status as a bridge publishes it, for a fish that is heard.
pub fn link_status(id: u8) -> LinkStatus {
    LinkStatus {
        fish: FishId::new(id).unwrap(),
        state: LinkState::Up,
        reason: None,
        port: format!("/dev/pts/fish-{id}"),
        counters: shoal_proto::messages::LinkCounters {
            frames_rx: 100,
            frames_tx: 40,
            bytes_rx: 3100,
            bytes_tx: 900,
            frames_lost: 5,
            framing_errors: 1,
            crc_errors: 2,
            mac_rejects: 0,
            replay_rejects: 0,
            malformed: 0,
            cmds_sent: 3,
            cmds_acked: 3,
            cmds_failed: 0,
            retries: 1,
            port_opens: 1,
            hellos: 1,
        },
        last_heard_s: Some(now_s()),
        last_hello_s: None,
        t_s: now_s(),
    }
}

pub async fn put_json(session: &Session, key: &str, v: &impl serde::Serialize) {
    session
        .put(key, serde_json::to_vec(v).unwrap())
        .encoding(Encoding::APPLICATION_JSON)
        .await
        .expect("put");
}
