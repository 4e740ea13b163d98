//! MAVLink 2 encoding of poses (with the `mavlink` crate): `ODOMETRY` (#331) and
//! `VISION_POSITION_ESTIMATE` (#102), which PX4's EKF2 and ArduPilot's `ExternalNav` fuse, and
//! `ATT_POS_MOCAP` (#138) for mocap-style consumers.
//!
//! Every message carries a pose already in the output frame (see [`crate::frame`]): the world
//! frame is `MAV_FRAME_LOCAL_FRD` (x forward, y right, z down), the object frame
//! `MAV_FRAME_BODY_FRD`; quaternions are w, x, y, z and rotate object axes into world axes;
//! positions are metres, times the pose's sensor time in µs. Unknown velocities are NaN and every
//! covariance is "unknown" (NaN in its first element), as the MAVLink spec asks.
//!
//! Lost poses (flag `LOST`): `ODOMETRY` is sent with `quality = -1` ("failed"), while
//! `VISION_POSITION_ESTIMATE` and `ATT_POS_MOCAP`, which cannot say that a pose is bad, are
//! withheld.

use ::mavlink::dialects::common::{
    MavEstimatorType, MavFrame, ATT_POS_MOCAP_DATA, ODOMETRY_DATA, VISION_POSITION_ESTIMATE_DATA,
};
use ::mavlink::{MAVLinkV2MessageRaw, MavHeader};
use posestreamer_hal::{PoseFlags, PoseSample};

use crate::frame::euler_rpy;

/// Largest MAVLink 2 frame, bytes (unsigned: 10 header + 255 payload + 2 CRC; signed + 13).
pub const MAX_FRAME_LEN: usize = 280;
/// Message id of `ODOMETRY`.
pub const MSG_ID_ODOMETRY: u32 = 331;
/// Message id of `VISION_POSITION_ESTIMATE`.
pub const MSG_ID_VISION_POSITION_ESTIMATE: u32 = 102;
/// Message id of `ATT_POS_MOCAP`.
pub const MSG_ID_ATT_POS_MOCAP: u32 = 138;

/// One of the pose messages this module writes.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum MessageKind {
    /// `ODOMETRY` (#331).
    Odometry,
    /// `VISION_POSITION_ESTIMATE` (#102).
    VisionPositionEstimate,
    /// `ATT_POS_MOCAP` (#138).
    AttPosMocap,
}

/// Which messages are sent for each pose, in the order odometry, vision, mocap.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct MessageSet {
    /// Send `ODOMETRY`.
    pub odometry: bool,
    /// Send `VISION_POSITION_ESTIMATE`.
    pub vision_position_estimate: bool,
    /// Send `ATT_POS_MOCAP`.
    pub att_pos_mocap: bool,
}

impl MessageSet {
    /// All three messages (for tests and ground stations).
    pub const ALL: Self = Self {
        odometry: true,
        vision_position_estimate: true,
        att_pos_mocap: true,
    };
    /// `ODOMETRY` only.
    pub const ODOMETRY: Self = Self {
        odometry: true,
        vision_position_estimate: false,
        att_pos_mocap: false,
    };

    /// Parses a comma-separated list of `odometry`, `vision_position_estimate` (or `vision`),
    /// `att_pos_mocap` (or `mocap`), or `all`; the error holds the first unknown word (or the
    /// whole list when it names no message).
    pub fn parse(list: &str) -> Result<Self, String> {
        let mut set = Self {
            odometry: false,
            vision_position_estimate: false,
            att_pos_mocap: false,
        };
        for word in list.split(',').map(str::trim).filter(|w| !w.is_empty()) {
            match word.to_ascii_lowercase().as_str() {
                "odometry" => set.odometry = true,
                "vision_position_estimate" | "vision" => set.vision_position_estimate = true,
                "att_pos_mocap" | "mocap" => set.att_pos_mocap = true,
                "all" => set = Self::ALL,
                _ => return Err(word.to_owned()),
            }
        }
        if set.kinds().next().is_none() {
            return Err(list.to_owned());
        }
        Ok(set)
    }

    /// The enabled kinds, in sending order.
    pub fn kinds(self) -> impl Iterator<Item = MessageKind> {
        [
            (self.odometry, MessageKind::Odometry),
            (
                self.vision_position_estimate,
                MessageKind::VisionPositionEstimate,
            ),
            (self.att_pos_mocap, MessageKind::AttPosMocap),
        ]
        .into_iter()
        .filter_map(|(on, k)| on.then_some(k))
    }
}

impl Default for MessageSet {
    /// `ODOMETRY` only: a flight controller that got the same pose as two or three messages would
    /// fuse it more than once.
    fn default() -> Self {
        Self::ODOMETRY
    }
}

/// MAVLink identity and message choice.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct MavlinkOptions {
    /// Our system id (1..=255).
    pub system_id: u8,
    /// Our component id (197 = `MAV_COMP_ID_VISUAL_INERTIAL_ODOMETRY`).
    pub component_id: u8,
    /// Messages sent per pose.
    pub messages: MessageSet,
}

impl Default for MavlinkOptions {
    fn default() -> Self {
        Self {
            system_id: 1,
            component_id: 197,
            messages: MessageSet::default(),
        }
    }
}

/// `quality` of `ODOMETRY` (−1 failed, 1..=100 worst..best) from confidence and flags.
pub fn quality(pose: &PoseSample) -> i8 {
    if pose.flags.contains(PoseFlags::LOST) {
        return -1;
    }
    let c = if pose.confidence.is_finite() {
        pose.confidence.clamp(0.0, 1.0)
    } else {
        0.0
    };
    // 0 would mean "unknown": a tracked pose of confidence 0 is the worst quality, 1.
    ((c * 100.0).round() as i8).max(1)
}

/// Writes MAVLink 2 frames, counting the packet sequence number (wraps at 256).
#[derive(Clone, Debug)]
pub struct Encoder {
    options: MavlinkOptions,
    sequence: u8,
}

/// "Unknown" covariance: NaN in the first element.
fn unknown_covariance() -> [f32; 21] {
    let mut c = [0.0f32; 21];
    c[0] = f32::NAN;
    c
}

impl Encoder {
    /// An encoder with the given identity; the first packet has sequence 0.
    pub fn new(options: MavlinkOptions) -> Self {
        Self {
            options,
            sequence: 0,
        }
    }

    /// The options.
    pub fn options(&self) -> &MavlinkOptions {
        &self.options
    }

    /// The sequence number the next packet gets.
    pub fn next_sequence(&self) -> u8 {
        self.sequence
    }

    /// True when `kind` is sent for `pose` (lost poses only go out as `ODOMETRY`).
    pub fn sends(&self, kind: MessageKind, pose: &PoseSample) -> bool {
        kind == MessageKind::Odometry || !pose.flags.contains(PoseFlags::LOST)
    }

    fn header(&mut self) -> MavHeader {
        let h = MavHeader {
            system_id: u32::from(self.options.system_id),
            component_id: self.options.component_id,
            sequence: self.sequence,
        };
        self.sequence = self.sequence.wrapping_add(1);
        h
    }

    /// One frame of `kind` for `pose` (output frame); `reset_counter` counts re-initialisations.
    pub fn encode(
        &mut self,
        kind: MessageKind,
        pose: &PoseSample,
        reset_counter: u8,
    ) -> MAVLinkV2MessageRaw {
        let [x, y, z] = pose.position_m.map(|v| v as f32);
        let q = pose.orientation_wxyz.map(|v| v as f32);
        let header = self.header();
        let mut raw = MAVLinkV2MessageRaw::new();
        match kind {
            MessageKind::Odometry => {
                let m = ODOMETRY_DATA {
                    time_usec: pose.t_us,
                    x,
                    y,
                    z,
                    q,
                    vx: f32::NAN,
                    vy: f32::NAN,
                    vz: f32::NAN,
                    rollspeed: f32::NAN,
                    pitchspeed: f32::NAN,
                    yawspeed: f32::NAN,
                    pose_covariance: unknown_covariance(),
                    velocity_covariance: unknown_covariance(),
                    frame_id: MavFrame::MAV_FRAME_LOCAL_FRD,
                    child_frame_id: MavFrame::MAV_FRAME_BODY_FRD,
                    reset_counter,
                    estimator_type: MavEstimatorType::MAV_ESTIMATOR_TYPE_VISION,
                    quality: quality(pose),
                };
                raw.serialize_message_data(header, &m);
            }
            MessageKind::VisionPositionEstimate => {
                let [roll, pitch, yaw] = euler_rpy(pose.orientation_wxyz).map(|v| v as f32);
                let m = VISION_POSITION_ESTIMATE_DATA {
                    usec: pose.t_us,
                    x,
                    y,
                    z,
                    roll,
                    pitch,
                    yaw,
                    covariance: unknown_covariance(),
                    reset_counter,
                };
                raw.serialize_message_data(header, &m);
            }
            MessageKind::AttPosMocap => {
                let m = ATT_POS_MOCAP_DATA {
                    time_usec: pose.t_us,
                    q,
                    x,
                    y,
                    z,
                    covariance: unknown_covariance(),
                };
                raw.serialize_message_data(header, &m);
            }
        }
        raw
    }
}

#[cfg(test)]
mod test {
    use super::*;
    use ::mavlink::dialects::common::MavMessage;
    use ::mavlink::{MavlinkReader, MavlinkVersion};

    fn pose() -> PoseSample {
        PoseSample {
            t_us: 1_234_567,
            position_m: [0.5, -0.25, 1.5],
            orientation_wxyz: [0.5, 0.5, 0.5, 0.5],
            confidence: 0.8,
            flags: PoseFlags::TRACKING,
        }
    }

    fn decode(bytes: &[u8]) -> (MavHeader, MavMessage) {
        let mut r = MavlinkReader::new(bytes);
        r.read_message::<MavMessage>(MavlinkVersion::V2).unwrap()
    }

    #[test]
    fn odometry_round_trips_through_the_crate_parser() {
        let mut enc = Encoder::new(MavlinkOptions {
            system_id: 7,
            component_id: 197,
            messages: MessageSet::ALL,
        });
        let raw = enc.encode(MessageKind::Odometry, &pose(), 3);
        let bytes = raw.raw_bytes();
        assert_eq!(bytes[0], 0xFD, "MAVLink 2 magic");
        let (h, m) = decode(bytes);
        assert_eq!((h.system_id, h.component_id, h.sequence), (7, 197, 0));
        let MavMessage::ODOMETRY(o) = m else {
            panic!("not ODOMETRY: {m:?}")
        };
        assert_eq!(o.time_usec, 1_234_567);
        assert_eq!([o.x, o.y, o.z], [0.5, -0.25, 1.5]);
        assert_eq!(o.q, [0.5, 0.5, 0.5, 0.5]);
        assert_eq!(o.frame_id, MavFrame::MAV_FRAME_LOCAL_FRD);
        assert_eq!(o.child_frame_id, MavFrame::MAV_FRAME_BODY_FRD);
        assert_eq!((o.reset_counter, o.quality), (3, 80));
        assert!(o.vx.is_nan() && o.pose_covariance[0].is_nan());
        assert_eq!(enc.next_sequence(), 1);
    }

    #[test]
    fn vision_and_mocap_carry_the_pose() {
        let mut enc = Encoder::new(MavlinkOptions::default());
        let (_, m) = decode(
            enc.encode(MessageKind::VisionPositionEstimate, &pose(), 1)
                .raw_bytes(),
        );
        let MavMessage::VISION_POSITION_ESTIMATE(v) = m else {
            panic!("{m:?}")
        };
        // q = (0.5, 0.5, 0.5, 0.5): roll 90°, pitch 0, yaw 90°.
        let d = std::f32::consts::FRAC_PI_2;
        assert!((v.roll - d).abs() < 1e-6 && v.pitch.abs() < 1e-6 && (v.yaw - d).abs() < 1e-6);
        assert_eq!((v.usec, v.reset_counter), (1_234_567, 1));
        let (h, m) = decode(enc.encode(MessageKind::AttPosMocap, &pose(), 1).raw_bytes());
        assert_eq!(h.sequence, 1);
        let MavMessage::ATT_POS_MOCAP(a) = m else {
            panic!("{m:?}")
        };
        assert_eq!((a.q, a.x, a.time_usec), ([0.5; 4], 0.5, 1_234_567));
    }

    #[test]
    fn message_sets_parse() {
        assert_eq!(MessageSet::parse("odometry"), Ok(MessageSet::ODOMETRY));
        assert_eq!(MessageSet::parse("all"), Ok(MessageSet::ALL));
        assert_eq!(
            MessageSet::parse("Vision, mocap"),
            Ok(MessageSet {
                odometry: false,
                vision_position_estimate: true,
                att_pos_mocap: true
            })
        );
        assert_eq!(MessageSet::parse("odometry,gps"), Err("gps".into()));
        assert_eq!(MessageSet::parse(" , "), Err(" , ".into()));
    }

    #[test]
    fn quality_maps_confidence_and_lost() {
        let mut p = pose();
        assert_eq!(quality(&p), 80);
        p.confidence = 0.0;
        assert_eq!(quality(&p), 1);
        p.confidence = f32::NAN;
        assert_eq!(quality(&p), 1);
        p.confidence = 2.0;
        assert_eq!(quality(&p), 100);
        p.flags = PoseFlags::LOST;
        assert_eq!(quality(&p), -1);
        let enc = Encoder::new(MavlinkOptions::default());
        assert!(enc.sends(MessageKind::Odometry, &p));
        assert!(!enc.sends(MessageKind::AttPosMocap, &p));
    }
}
