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

/// The schema in docs/ is the one the reader's types make. To write it
/// anew after changing the format: `SHOAL_WRITE_SCHEMA=1 cargo test -p
/// shoal-scenario schema`.
#[test]
fn the_schema_in_docs_is_the_readers() {
    let path =
        std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../docs/scenario.schema.json");
    let made = serde_json::to_string_pretty(&super::json_schema()).unwrap() + "\n";
    if std::env::var_os("SHOAL_WRITE_SCHEMA").is_some() {
        std::fs::write(&path, &made).unwrap();
    }
    let kept = std::fs::read_to_string(&path).unwrap_or_default();
    assert!(
        kept == made,
        "docs/scenario.schema.json is not the reader's: SHOAL_WRITE_SCHEMA=1 cargo test -p shoal-scenario schema"
    );
    // Every example is valid by the schema, and a file with a key the
    // reader refuses is not.
    let schema = super::json_schema();
    let validator = jsonschema::validator_for(&schema).unwrap();
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../scenarios");
    let mut files: Vec<_> = std::fs::read_dir(&dir)
        .unwrap()
        .flatten()
        .map(|e| e.path())
        .collect();
    files.extend(
        std::fs::read_dir(dir.join("known_failing"))
            .unwrap()
            .flatten()
            .map(|e| e.path()),
    );
    let mut checked = 0;
    for f in files
        .iter()
        .filter(|f| f.extension().is_some_and(|x| x == "toml"))
    {
        let value: toml::Value = toml::from_str(&std::fs::read_to_string(f).unwrap()).unwrap();
        let json = serde_json::to_value(value).unwrap();
        let errors: Vec<String> = validator
            .iter_errors(&json)
            .map(|e| e.to_string())
            .collect();
        assert!(errors.is_empty(), "{}: {errors:?}", f.display());
        checked += 1;
    }
    assert!(checked >= 7, "{checked}");
    let bad: toml::Value =
        toml::from_str(&format!("{GOOD}\n[radio]\nloss = 0.1\nburst = 3\n")).unwrap();
    assert!(!validator.is_valid(&serde_json::to_value(bad).unwrap()));
}
