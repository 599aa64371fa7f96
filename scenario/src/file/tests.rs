//! The file's errors name the file, the line and the value.

use std::path::Path;

use super::*;

const GOOD: &str = r#"
name = "one swim"
duration_s = 20

[[fish]]
id = 1
start = { x_m = 0.3, y_m = 0.5 }

[[action]]
name = "swim"
at_s = 1
fish = 1
mission = { kind = "swim", frequency_hz = 2, amplitude_deg = 30, duration_s = 2 }

[[expect]]
mission = "swim"
state = "succeeded"
"#;

fn err(text: &str) -> ScenarioError {
    parse(Path::new("bad.toml"), text).expect_err("refused")
}

#[test]
fn a_good_file_reads_into_its_fish_actions_and_expectations() {
    let s = parse(Path::new("good.toml"), GOOD).unwrap();
    assert_eq!(s.name, "one swim");
    assert_eq!(s.duration, Duration::from_secs(20));
    assert_eq!(s.setup.fish.len(), 1);
    assert_eq!(s.actions[0].line, 9);
    assert_eq!(s.actions[0].when, When::At(Duration::from_secs(1)));
    assert!(matches!(
        s.expects[0].check,
        Check::MissionEnds {
            state: EndState::Succeeded,
            ..
        }
    ));
}

#[test]
fn an_unknown_key_is_named_with_its_line() {
    let e = err(&GOOD.replace("state = \"succeeded\"", "state = \"succeeded\"\nwithin = 3"));
    assert_eq!(e.line, Some(18), "{e}");
    assert!(e.to_string().starts_with("bad.toml:18: "), "{e}");
    assert!(e.message.contains("within"), "{e}");
}

#[test]
fn a_mission_the_rest_api_would_refuse_is_an_error_in_the_file() {
    let e = err(&GOOD.replace("amplitude_deg = 30", "amplitude_deg = 95"));
    assert_eq!(e.line, Some(9), "{e}");
    assert!(
        e.message.contains("95") || e.message.contains("amplitude"),
        "{e}"
    );
    let e = err(&GOOD.replace("kind = \"swim\"", "kind = \"swimm\""));
    assert_eq!(e.line, Some(13), "{e}");
    assert!(e.message.contains("swimm"), "{e}");
}

#[test]
fn references_to_missing_names_and_fish_are_refused() {
    let e = err(&GOOD.replace("mission = \"swim\"", "mission = \"swim2\""));
    assert!(e.message.contains("\"swim2\""), "{e}");
    assert_eq!(e.line, Some(15), "the [[expect]] table");
    let e = err(&GOOD.replace("fish = 1\nmission", "fish = 4\nmission"));
    assert!(
        e.message.contains("fish = 4") && e.message.contains("its fish: 1"),
        "{e}"
    );
}

#[test]
fn bad_values_name_the_value_and_its_range() {
    let e = err(&GOOD.replace("duration_s = 20", "duration_s = -3"));
    assert_eq!(e.line, Some(3));
    assert!(e.message.contains("-3"), "{e}");
    let e = err(&GOOD.replace("y_m = 0.5", "y_m = 1.5"));
    assert!(e.message.contains("outside"), "{e}");
    let e = err(&GOOD.replace("at_s = 1\n", "at_s = 1\nestop = true\n"));
    assert!(e.message.contains("one thing"), "{e}");
    let e = err(&format!(
        "{GOOD}\n[[expect]]\nmin_fish_gap_m = 0.1\nmax_wall_contact_s = 0\n"
    ));
    assert!(e.message.contains("one thing"), "{e}");
    let e = err(&format!(
        "{GOOD}\n[[fault]]\nkind = \"radio_outage\"\nat_s = 3\nfish = 1\n"
    ));
    assert!(e.message.contains("until_s"), "{e}");
}

#[test]
fn a_file_that_is_not_toml_says_where() {
    let e = err("duration_s = 20\n[[fish]\n");
    assert_eq!(e.line, Some(2), "{e}");
}
