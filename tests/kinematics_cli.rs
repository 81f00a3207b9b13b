//! `teleop kinematics` as a user runs it: fk, ik and jacobian agree with each
//! other through the command's own JSON, and bad input is named.

use std::process::Command;

fn teleop(args: &[&str]) -> (bool, String, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_teleop"))
        .args(args)
        .output()
        .expect("run teleop");
    (
        out.status.success(),
        String::from_utf8_lossy(&out.stdout).into_owned(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

fn json(args: &[&str]) -> serde_json::Value {
    let (ok, out, err) = teleop(args);
    assert!(ok, "{err}");
    serde_json::from_str(&out).unwrap()
}

#[test]
fn ik_of_an_fk_pose_finds_and_selects_the_joint_vector() {
    let q = "10,20,30,40,50,60";
    let fk = json(&["kinematics", "fk", "--deg", "--q", q, "--json"]);
    let p = &fk["pose"];
    assert_eq!(p["matrix"].as_array().unwrap().len(), 4);
    let pose: Vec<String> = p["position"]
        .as_array()
        .unwrap()
        .iter()
        .chain(p["quaternion"].as_array().unwrap())
        .map(|v| v.as_f64().unwrap().to_string())
        .collect();
    let ik = json(&[
        "kinematics",
        "ik",
        "--deg",
        "--pose",
        &pose.join(","),
        "--from",
        "9,19,29,39,49,59",
        "--json",
    ]);
    let sols = ik["solutions"].as_array().unwrap();
    assert_eq!(sols.len(), 8);
    let i = ik["selected"].as_u64().expect("a feasible solution") as usize;
    let got: Vec<f64> = sols[i]["q"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_f64().unwrap())
        .collect();
    for (g, w) in got.iter().zip([10.0, 20.0, 30.0, 40.0, 50.0, 60.0]) {
        assert!((g - w).abs() < 1e-6, "{got:?}");
    }
    assert_eq!(sols[i]["arm"], "front-elbow-up");
    assert!(sols.iter().any(|s| s["feasible"] == false));
}

#[test]
fn jacobian_is_six_by_six_in_the_base_frame() {
    let j = json(&[
        "kinematics",
        "jacobian",
        "--q",
        "0.1,0.2,0.3,0.4,0.5,0.6",
        "--json",
    ]);
    assert_eq!(j["frame"], "base");
    let rows = j["jacobian"].as_array().unwrap();
    assert!(rows.len() == 6 && rows.iter().all(|r| r.as_array().unwrap().len() == 6));
}

#[test]
fn an_unreachable_pose_selects_nothing() {
    let ik = json(&["kinematics", "ik", "--pose", "3,0,0,1,0,0,0", "--json"]);
    assert!(ik["selected"].is_null());
    let (ok, out, _) = teleop(&["kinematics", "ik", "--pose", "3,0,0,1,0,0,0"]);
    assert!(ok && out.contains("must not move"), "{out}");
}

#[test]
fn bad_vectors_are_named() {
    let (ok, _, err) = teleop(&["kinematics", "fk", "--q", "1,2,3"]);
    assert!(
        !ok && err.contains("--q") && err.contains("3 values, expected 6"),
        "{err}"
    );
    let (ok, _, err) = teleop(&["kinematics", "ik", "--pose", "0.4,0,0.5,2,0,0,0"]);
    assert!(!ok && err.contains("unit quaternion"), "{err}");
    // four printed decimals of a unit quaternion are taken (and normalised)
    let (ok, out, err) = teleop(&[
        "kinematics",
        "ik",
        "--pose",
        "0.457,0,0.635,0,-0.7071,0,-0.7071",
        "--json",
    ]);
    assert!(ok && out.ends_with('\n'), "{err}{out}");
    let ik: serde_json::Value = serde_json::from_str(&out).unwrap();
    assert_eq!(ik["unit"], "rad");
    // --from picks among the A465's eight; the pantograph has one
    let (ok, _, err) = teleop(&[
        "kinematics",
        "ik",
        "--robot",
        "twin-pantograph",
        "--pose",
        "0.25,0,0.2,1,0,0,0",
        "--from",
        "1,2",
    ]);
    assert!(!ok && err.contains("--from"), "{err}");
    let (ok, _, err) = teleop(&["kinematics", "fk", "--q", "1,2,x,4,5,6"]);
    assert!(!ok && err.contains("not a comma-separated list"), "{err}");
}

#[test]
fn the_twin_pantograph_round_trips_its_home_pose() {
    // Handle vertical, 25 cm in front of the base, midway between the planes.
    let pose = "0.25,0,0.2275,0.7071067811865476,-0.7071067811865476,0,0";
    let ik = json(&[
        "kinematics",
        "ik",
        "--robot",
        "twin-pantograph",
        "--pose",
        pose,
        "--json",
    ]);
    assert_eq!(ik["selected"], 0);
    let q: Vec<String> = ik["solutions"][0]["q"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_f64().unwrap().to_string())
        .collect();
    assert_eq!(q.len(), 7);
    let fk = json(&[
        "kinematics",
        "fk",
        "--robot",
        "twin-pantograph",
        "--q",
        &q.join(","),
        "--json",
    ]);
    let p: Vec<f64> = fk["pose"]["position"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_f64().unwrap())
        .collect();
    assert!(
        (p[0] - 0.25).abs() < 1e-9 && p[1].abs() < 1e-9 && (p[2] - 0.2275).abs() < 1e-9,
        "{p:?}"
    );
    let j = json(&[
        "kinematics",
        "jacobian",
        "--robot",
        "twin-pantograph",
        "--q",
        &q.join(","),
        "--json",
    ]);
    let rows = j["jacobian"].as_array().unwrap();
    assert!(rows.len() == 6 && rows.iter().all(|r| r.as_array().unwrap().len() == 7));
    // Encoder readings that tear the handle apart are a named error.
    let (ok, _, err) = teleop(&[
        "kinematics",
        "fk",
        "--robot",
        "twin-pantograph",
        "--q",
        "0,0.5,-0.5,1.2,0.5,-0.5,0",
    ]);
    assert!(!ok && err.contains("--q"), "{err}");
}
