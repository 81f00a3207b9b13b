//! The stations' safety stage: bad readings and bad packets end in zero
//! torque and a latched fault naming the variable.
use super::*;
use crate::cartesian::{scenario, setup};
use crate::config::SimConfig;
use teleop_control::kinematics::pantograph::{self, PantographParams};

const DT: f64 = 1e-3;

struct Master {
    q: MasterJoints,
    button: bool,
    written: Option<MasterJoints>,
}

impl MasterHardware for Master {
    fn read(&mut self) -> (MasterJoints, bool) {
        (self.q, self.button)
    }
    fn write(&mut self, torque: &MasterJoints) {
        self.written = Some(*torque);
    }
}

struct Slave {
    q: SlaveJoints,
    written: Option<SlaveJoints>,
}

impl SlaveHardware for Slave {
    fn read(&mut self) -> (SlaveJoints, SlaveJoints) {
        (self.q, SlaveJoints::zeros())
    }
    fn write(&mut self, torque: &SlaveJoints) {
        self.written = Some(*torque);
    }
}

fn cfg() -> SimConfig {
    SimConfig::parse("[cartesian]\nidentification = \"datasheet\"\n", "<test>").unwrap()
}

fn master() -> (MasterStation, Master) {
    let p = PantographParams::default();
    let q = pantograph::inverse(&p, &p.home()).unwrap();
    let station = setup::master_station(&cfg(), "<test>").unwrap();
    let hw = Master {
        q,
        button: false,
        written: None,
    };
    (station, hw)
}

fn slave() -> (SlaveStation, Slave) {
    let cfg = cfg();
    let sc = scenario::find("crs-free").unwrap();
    let q0 = setup::slave_start(&cfg, &sc, "<test>").unwrap();
    let station = setup::slave_station(&cfg, &q0, "<test>").unwrap();
    (
        station,
        Slave {
            q: q0,
            written: None,
        },
    )
}

#[test]
fn inconsistent_master_encoders_latch_a_kinematics_fault_with_zero_torque() {
    let (mut s, mut hw) = master();
    s.step(&mut hw, DT).unwrap();
    hw.q[0] += 0.5;
    let f = s.step(&mut hw, DT).unwrap_err();
    assert!(matches!(f, Fault::MasterKinematics(_)), "{f}");
    assert_eq!(hw.written, Some(MasterJoints::zeros()));
    // Latched: good readings again do not move the device.
    hw.q[0] -= 0.5;
    hw.written = None;
    assert_eq!(s.step(&mut hw, DT), Err(f));
    assert_eq!(hw.written, Some(MasterJoints::zeros()));
    s.clear_fault();
    assert!(s.step(&mut hw, DT).is_ok());
}

#[test]
fn a_non_finite_wrench_from_the_slave_is_refused_by_name() {
    let (mut s, mut hw) = master();
    let mut up = UpPacket::idle();
    up.engaged = true;
    up.wrench[2] = f64::NAN;
    s.receive(&up);
    let f = s.step(&mut hw, DT).unwrap_err();
    assert!(
        matches!(
            f,
            Fault::InvalidRemote {
                joint: 2,
                variable: RemoteVariable::Wrench,
                ..
            }
        ),
        "{f}"
    );
    assert_eq!(hw.written, Some(MasterJoints::zeros()));
}

#[test]
fn a_bad_master_pose_or_an_encoder_out_of_range_stops_the_slave() {
    let (mut s, mut hw) = slave();
    let ok = s.step(&mut hw, None, DT).unwrap();
    assert_eq!(ok.output.phase, Phase::Startup);
    let mut down = DownPacket {
        tick: 1,
        pose: ok.tool,
        twist: Twist::zeros(),
        button: false,
        wave: Twist::zeros(),
    };
    down.pose.translation.vector.x = f64::NAN;
    s.receive(&down);
    let f = s.step(&mut hw, None, DT).unwrap_err();
    assert!(
        matches!(
            f,
            Fault::InvalidRemote {
                variable: RemoteVariable::MasterPose,
                ..
            }
        ),
        "{f}"
    );
    assert_eq!(hw.written, Some(SlaveJoints::zeros()));
    s.clear_fault();
    let mut fast = down;
    fast.pose = ok.tool;
    fast.twist[0] = 20.0;
    s.receive(&fast);
    assert!(matches!(
        s.step(&mut hw, None, DT),
        Err(Fault::InvalidRemote {
            variable: RemoteVariable::MasterTwist,
            ..
        })
    ));
    s.clear_fault();
    hw.q[1] = 3.0;
    assert!(matches!(
        s.step(&mut hw, None, DT),
        Err(Fault::PositionOutOfRange { joint: 1, .. })
    ));
    hw.q[1] = f64::NAN;
    s.clear_fault();
    assert_eq!(
        s.step(&mut hw, None, DT),
        Err(Fault::NonFiniteSensor { joint: 1 })
    );
}
