//! The phone's replies as text: buffers found or refused, identities, the poll state's
//! threshold, sessions and resume checks, and frame lines that read back to the same doubles.

use super::*;

fn with_g() -> &'static str {
    r#"{"crc32":1,"title":"Acceleration with g","localTitle":"Beschleunigung mit g",
        "category":"Raw Sensors",
        "buffers":[{"name":"acc_time","size":0},{"name":"accX","size":0},
                   {"name":"accY","size":0},{"name":"accZ","size":0},{"name":"acc","size":0}],
        "inputs":[{"source":"accelerometer","outputs":[{"x":"accX"},{"y":"accY"},{"z":"accZ"},{"t":"acc_time"}]}],
        "export":[]}"#
}

fn buffers() -> Buffers {
    parse_config(with_g()).unwrap()
}

#[test]
fn phyphox_config_finds_the_accelerometer_buffers() {
    let b = buffers();
    assert_eq!(
        (b.time.as_str(), b.x.as_str(), b.y.as_str(), b.z.as_str()),
        ("acc_time", "accX", "accY", "accZ")
    );
    assert_eq!(b.title, "Beschleunigung mit g");
    // Renamed buffers follow the `inputs`, not the names.
    let renamed = with_g().replace("\"accX\"", "\"ax\"");
    assert_eq!(parse_config(&renamed).unwrap().x, "ax");
}

#[test]
fn phyphox_config_refuses_linear_acceleration_and_says_what_to_open() {
    let linear = with_g()
        .replace("\"accelerometer\"", "\"linear_acceleration\"")
        .replace("Beschleunigung mit g", "Acceleration (without g)");
    let e = parse_config(&linear).unwrap_err().to_string();
    assert!(e.contains("\"Acceleration (without g)\""), "{e}");
    assert!(e.contains("removes gravity"), "{e}");
    assert!(
        e.contains("open the \"Acceleration with g\" experiment"),
        "{e}"
    );
    let other = r#"{"title":"Pendulum","buffers":[{"name":"gyrX"}],"inputs":[{"source":"gyroscope","outputs":[{"x":"gyrX"}]}]}"#;
    let e = parse_config(other).unwrap_err().to_string();
    assert!(
        e.contains("\"Pendulum\"") && e.contains("Acceleration with g"),
        "{e}"
    );
    assert!(matches!(
        parse_config("<html>"),
        Err(PhoneError::Protocol { .. })
    ));
}

#[test]
fn phyphox_meta_names_the_phone_and_its_sensor() {
    let id = parse_meta(
        r#"{"deviceModel":"Pixel 7","deviceManufacturer":"Google","version":"1.1.16",
            "sensors":{"accelerometer":{"Name":"LSM6DSO Accelerometer","Vendor":"STMicro","Range":78.4}}}"#,
    );
    assert_eq!(
        id.describe(),
        "Google Pixel 7, accelerometer LSM6DSO Accelerometer (STMicro)"
    );
    assert_eq!(parse_meta("not json"), Identity::default());
}

fn reply(times: &[Option<f64>], session: &str, measuring: bool) -> String {
    let col = |f: &dyn Fn(f64) -> f64| {
        times
            .iter()
            .map(|t| t.map_or("null".to_string(), |t| format!("{:e}", f(t))))
            .collect::<Vec<_>>()
            .join(",")
    };
    format!(
        r#"{{"buffer":{{"acc_time":{{"size":0,"updateMode":"partial","buffer":[{}]}},
             "accX":{{"size":0,"updateMode":"partial","buffer":[{}]}},
             "accY":{{"size":0,"updateMode":"partial","buffer":[{}]}},
             "accZ":{{"size":0,"updateMode":"partial","buffer":[{}]}}}},
           "status":{{"session":"{session}","measuring":{measuring},"timedRun":false,"countDown":0}}}}"#,
        col(&|t| t),
        col(&|t| t + 1.0),
        col(&|t| t + 2.0),
        col(&|_| 9.81)
    )
}

#[test]
fn phyphox_poll_state_advances_t_skips_repeats_and_nulls() {
    let b = buffers();
    let mut s = PollState::default();
    assert_eq!(s.query(&b), "acc_time=full&accX=full&accY=full&accZ=full");
    let p = s.accept(parse_get(&reply(&[Some(0.01), Some(0.02)], "a", true), &b).unwrap());
    assert_eq!(p.frames.len(), 2);
    assert_eq!(p.frames[1].raw, [1.02, 2.02, 9.81]);
    assert_eq!(s.threshold(), Some(0.02));
    assert_eq!(
        s.query(&b),
        "acc_time=0.02&accX=0.02%7Cacc_time&accY=0.02%7Cacc_time&accZ=0.02%7Cacc_time"
    );
    // A server that repeats the last sample, and a null in the middle.
    let p = s.accept(parse_get(&reply(&[Some(0.02), None, Some(0.04)], "a", true), &b).unwrap());
    assert_eq!((p.frames.len(), p.repeated, p.nulls), (1, 1, 1));
    assert_eq!(s.threshold(), Some(0.04));
    // Columns of different lengths: cut to the shortest, T only as far as that.
    let mut r = parse_get(&reply(&[Some(0.05), Some(0.06)], "a", true), &b).unwrap();
    r.xyz[2].pop();
    let p = s.accept(r);
    assert_eq!(p.frames.len(), 1);
    assert_eq!(s.threshold(), Some(0.05));
}

#[test]
fn phyphox_new_session_resets_t() {
    let b = buffers();
    let mut s = PollState::default();
    s.accept(parse_get(&reply(&[Some(5.0)], "a", true), &b).unwrap());
    let p = s.accept(parse_get(&reply(&[Some(6.0)], "b", true), &b).unwrap());
    assert!(p.restarted && p.frames.is_empty());
    assert_eq!(s.threshold(), None);
    let p = s.accept(parse_get(&reply(&[Some(0.01)], "b", false), &b).unwrap());
    assert_eq!(p.frames.len(), 1);
    assert!(!p.measuring);
}

#[test]
fn phyphox_resume_keeps_the_saved_point_unless_the_buffers_restarted() {
    let b = buffers();
    let saved = Resume {
        session: Some("a".into()),
        after_t_s: 5.0,
    };
    // The same session, time past the point: the point is kept, nothing handed out twice.
    let mut s = PollState::resuming(&saved);
    assert_eq!(s.query(&b), "acc_time=");
    let p = s.accept(parse_get(&reply(&[Some(7.0)], "a", true), &b).unwrap());
    assert!(p.frames.is_empty(), "{p:?}");
    assert!(p
        .resumed
        .as_deref()
        .is_some_and(|n| n.contains("resuming after t = 5 s")));
    assert_eq!(s.threshold(), Some(5.0));
    assert!(s.query(&b).starts_with("acc_time=5&"));
    let p = s.accept(parse_get(&reply(&[Some(6.0), Some(7.0)], "a", true), &b).unwrap());
    assert_eq!(p.frames.len(), 2);
    // Another session, or the same one whose time went back (cleared): from the start.
    for (last, session, why) in [
        (7.0, "b", "session is b, not a"),
        (2.0, "a", "time is at 2 s, before 5 s"),
    ] {
        let mut s = PollState::resuming(&saved);
        let p = s.accept(parse_get(&reply(&[Some(last)], session, true), &b).unwrap());
        let note = p.resumed.unwrap_or_default();
        assert!(
            note.contains(why) && note.contains("from the start"),
            "{note}"
        );
        assert_eq!(s.threshold(), None);
        assert_eq!(s.session(), Some(session));
        assert!(s.query(&b).starts_with("acc_time=full"));
    }
    // The daemon's tracker: a new session forgets the point; frames move it.
    let mut t = ResumeTracker::from_saved(Some(saved.clone()));
    assert_eq!(t.point(), Some(saved));
    t.session(Some("b".into()));
    assert_eq!(t.point(), None);
    t.frames(&[Frame {
        t_s: 0.5,
        raw: [0.0, 0.0, 9.8],
        temp_c: None,
        gyro_rad_s: None,
    }]);
    assert_eq!(t.point().map(|r| r.after_t_s), Some(0.5));
}

#[test]
fn phyphox_get_reports_a_bad_threshold_and_missing_buffers() {
    let b = buffers();
    assert!(matches!(
        parse_get(r#"{"error":"Invalid threshold."}"#, &b),
        Err(PhoneError::Protocol { .. })
    ));
    let r = parse_get(
        r#"{"buffer":{},"status":{"session":"x","measuring":true}}"#,
        &b,
    )
    .unwrap();
    assert!(r.time.is_empty());
}

#[test]
fn phyphox_frame_lines_read_back_to_the_same_doubles() {
    let f = Frame {
        t_s: 12.510000001,
        raw: [0.1 + 0.2, -9.80665, 1e-7],
        temp_c: None,
        gyro_rad_s: None,
    };
    let line = frame_line(&f);
    let back: Vec<f64> = line.trim().split(',').map(|s| s.parse().unwrap()).collect();
    assert_eq!(back, vec![f.t_s, f.raw[0], f.raw[1], f.raw[2]]);
}
