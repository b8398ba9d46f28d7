//! The project's MJCF assets compile (MuJoCo 2.2.2) to exactly the models D4RL's `-v2`
//! datasets were collected with, and MuJoCo's load errors come back as values.

use crate::common::{assert_model_matches, load_json, model_mismatches};
use reg::envs::locomotion::Robot;
use reg::mujoco::{Model, MujocoError};
use std::path::Path;

const ROBOTS: [Robot; 4] = [
    Robot::Hopper,
    Robot::Walker2d,
    Robot::HalfCheetah,
    Robot::Ant,
];

fn reference(robot: Robot) -> serde_json::Value {
    load_json(&format!("models/{}.json", robot.name()))
}

fn check(robot: Robot) {
    let model = robot.model().expect("asset compiles");
    assert_model_matches(&model, &reference(robot));
}

#[test]
fn hopper_model_matches_reference() {
    check(Robot::Hopper);
}

#[test]
fn walker2d_model_matches_reference() {
    check(Robot::Walker2d);
}

#[test]
fn halfcheetah_model_matches_reference() {
    check(Robot::HalfCheetah);
}

#[test]
fn ant_model_matches_reference() {
    check(Robot::Ant);
}

#[test]
fn reference_frame_skip_matches_env() {
    for robot in ROBOTS {
        let env = reg::envs::locomotion::make(robot).unwrap();
        let want = reference(robot)["frame_skip"].as_u64().unwrap() as usize;
        assert_eq!(
            reg::envs::Env::spec(&env).frame_skip,
            want,
            "{}",
            robot.name()
        );
    }
}

/// The asset files on disk are the ones compiled into the binary, and load from a path.
#[test]
fn asset_files_load_from_disk_identically() {
    for robot in ROBOTS {
        let path = Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("assets")
            .join(format!("{}.xml", robot.name()));
        let text = std::fs::read_to_string(&path).unwrap();
        assert_eq!(
            text,
            robot.xml(),
            "{} differs from the embedded asset",
            path.display()
        );
        let model = Model::from_xml_file(&path).unwrap();
        assert_model_matches(&model, &reference(robot));
    }
}

/// The checker itself catches a changed array, a changed name and a changed option.
#[test]
fn checker_detects_differences() {
    let xml = Robot::Hopper.xml();
    let good = Model::from_xml_str("hopper", xml).unwrap();
    assert!(model_mismatches(&good, &reference(Robot::Hopper)).is_none());

    let heavier = xml.replace(r#"friction="2.0""#, r#"friction="2.1""#);
    let model = Model::from_xml_str("hopper-friction", &heavier).unwrap();
    let msg = model_mismatches(&model, &reference(Robot::Hopper)).expect("friction differs");
    assert!(msg.contains("geom_friction"), "{msg}");

    let renamed = xml
        .replace(r#"name="foot_joint""#, r#"name="ankle""#)
        .replace(r#"joint="foot_joint""#, r#"joint="ankle""#);
    let model = Model::from_xml_str("hopper-renamed", &renamed).unwrap();
    let msg = model_mismatches(&model, &reference(Robot::Hopper)).expect("names differ");
    assert!(msg.contains("joint_names"), "{msg}");

    let euler = xml.replace(r#"integrator="RK4""#, r#"integrator="Euler""#);
    let model = Model::from_xml_str("hopper-euler", &euler).unwrap();
    let msg = model_mismatches(&model, &reference(Robot::Hopper)).expect("integrator differs");
    assert!(msg.contains("opt.integrator"), "{msg}");

    let mut extra = reference(Robot::Hopper);
    extra["geom_unknown_field"] = serde_json::json!([1.0]);
    let msg = model_mismatches(&good, &extra).expect("unknown key is reported");
    assert!(msg.contains("geom_unknown_field"), "{msg}");
}

#[test]
fn broken_xml_string_is_an_error_with_mujocos_message() {
    let err = Model::from_xml_str("broken.xml", "<mujoco><worldbody><body></mujoco>")
        .expect_err("mismatched tags must not compile");
    let text = err.to_string();
    assert!(matches!(err, MujocoError::Load { .. }), "{err:?}");
    assert!(text.contains("broken.xml"), "{text}");
    assert!(
        text.contains("XML_ERROR_MISMATCHED_ELEMENT"),
        "MuJoCo's own text is kept: {text}"
    );

    // Well-formed XML that MuJoCo's schema rejects.
    let err = Model::from_xml_str(
        "schema.xml",
        "<mujoco><worldbody><bogus/></worldbody></mujoco>",
    )
    .expect_err("unknown element must not compile");
    let text = err.to_string();
    assert!(text.contains("bogus"), "{text}");

    // A compile error (a joint in the world body) also comes back as a value.
    let err = Model::from_xml_str(
        "compile.xml",
        r#"<mujoco><worldbody><geom size="1" type="sphere"/><joint type="hinge"/></worldbody></mujoco>"#,
    )
    .expect_err("joint in world body");
    assert!(matches!(err, MujocoError::Load { .. }), "{err:?}");
    assert!(!err.to_string().contains("unknown error"), "{err}");
}

#[test]
fn missing_file_is_an_error_with_mujocos_message() {
    let path = Path::new("/nonexistent/dir/no_such_model.xml");
    let err = Model::from_xml_file(path).expect_err("missing file");
    let text = err.to_string();
    assert!(matches!(err, MujocoError::Load { .. }), "{err:?}");
    assert!(text.contains("no_such_model.xml"), "{text}");
    assert!(
        text.contains("XML_ERROR_FILE_NOT_FOUND"),
        "MuJoCo's own text is kept: {text}"
    );
    // The process survived MuJoCo's error path and MuJoCo still works afterwards.
    assert!(Robot::Hopper.model().is_ok());
}
