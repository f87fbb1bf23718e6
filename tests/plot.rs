//! `aerobat plot`: the figures of a lock-step stack flight are written as valid SVG and
//! PNG files; a copy of the recording with the estimate and truth decimated to 100 Hz and
//! the truth left out still plots (what is there, at the stamps' times) and names the
//! figure it skips; a file that is not a recording is refused with exit code 2.

use aerobat_recording::{open, Recorder, RecorderOptions};
use std::path::{Path, PathBuf};
use std::process::{Command, Output};

const FIGURES: [&str; 5] = ["path-xz", "motors", "z", "roll", "estimator-error"];

fn aerobat() -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_aerobat"));
    c.current_dir(PathBuf::from(env!("CARGO_MANIFEST_DIR")))
        .env("RUST_LOG", "warn");
    c
}

fn text(o: &Output) -> (String, String) {
    (
        String::from_utf8_lossy(&o.stdout).into_owned(),
        String::from_utf8_lossy(&o.stderr).into_owned(),
    )
}

/// The SVG parses as one `<svg>` element of the figure's width with axis titles, and the
/// PNG has the PNG signature and a 1200 px wide IHDR.
fn check_figure(dir: &Path, name: &str) {
    let svg = std::fs::read_to_string(dir.join(format!("{name}.svg"))).unwrap();
    let svg = svg.trim();
    assert!(
        svg.starts_with("<svg width=\"1200\"") && svg.ends_with("</svg>"),
        "{name}.svg"
    );
    assert_eq!(svg.matches("<svg").count(), 1, "{name}.svg");
    assert!(
        svg.contains(if name == "path-xz" { "x (m)" } else { "time (s)" }),
        "{name}.svg"
    );
    let png = std::fs::read(dir.join(format!("{name}.png"))).unwrap();
    assert!(png.len() > 10_000, "{name}.png: {} bytes", png.len());
    assert_eq!(&png[..8], b"\x89PNG\r\n\x1a\n", "{name}.png");
    assert_eq!(&png[12..16], b"IHDR");
    assert_eq!(
        u32::from_be_bytes(png[16..20].try_into().unwrap()),
        1200,
        "{name}.png width"
    );
}

/// Copies the stack topics of `src` to `dst`, keeping every 10th message of `decimate`
/// and none of `drop`.
fn copy_recording(src: &Path, dst: &Path, decimate: &[&str], drop: &[&str]) {
    let rec = open(src).unwrap();
    let mut out = Recorder::create(dst, RecorderOptions::default()).unwrap();
    let mut ids = std::collections::HashMap::new();
    for t in rec.topics() {
        // the stack's own (CDR) topics: the Foxglove view topics are not what the plots read
        if t.message_encoding != "cdr" {
            continue;
        }
        let s = t.schema.as_ref().unwrap();
        ids.insert(
            t.name.clone(),
            out.add_topic(&t.name, &s.name, &s.text, &t.message_encoding)
                .unwrap(),
        );
    }
    let mut count = std::collections::HashMap::<String, u64>::new();
    for m in rec.messages() {
        let n = count.entry(m.topic.to_string()).or_default();
        *n += 1;
        if !ids.contains_key(&*m.topic)
            || drop.contains(&&*m.topic)
            || (decimate.contains(&&*m.topic) && !(*n - 1).is_multiple_of(10))
        {
            continue;
        }
        out.record(
            ids[&*m.topic],
            m.seq,
            m.log_time_ns,
            m.publish_time_ns,
            &m.payload,
        )
        .unwrap();
    }
    out.finish().unwrap();
}

#[test]
fn plot_writes_the_figures_of_a_stack_flight() {
    // GIVEN a lock-step flight of the climb recorded by the stack under its own prefix
    let dir = tempfile::tempdir().unwrap();
    let rec = dir.path().join("climb.mcap");
    let prefix = aerobat_bus::unique_prefix("plot");
    // owned: its last iceoryx2 files go when this test is done (dropped last)
    let _owned = aerobat_bus::PrivatePrefix::named(&prefix);
    let f = aerobat()
        .args([
            "fly",
            "--mission",
            "config/missions/climb-1m.toml",
            "--prefix",
            &prefix,
            "--out",
        ])
        .arg(&rec)
        .output()
        .unwrap();
    assert!(f.status.success(), "{}", text(&f).1);

    // WHEN it is plotted
    let figs = dir.path().join("figs");
    let p = aerobat()
        .arg("plot")
        .arg(&rec)
        .arg("--out")
        .arg(&figs)
        .output()
        .unwrap();
    let (out, err) = text(&p);
    // THEN every figure is written, as SVG and PNG, and each file is listed
    assert!(p.status.success(), "{out}{err}");
    for name in FIGURES {
        for ext in ["svg", "png"] {
            let file = figs.join(format!("{name}.{ext}"));
            assert!(out.contains(&format!("wrote {}", file.display())), "{out}");
        }
        check_figure(&figs, name);
    }
    assert!(!err.contains("skipped"), "{err}");

    // WHEN a copy with the estimate decimated to 100 Hz and no truth is plotted
    let thin = dir.path().join("thin.mcap");
    copy_recording(&rec, &thin, &["aerobat/estimate"], &["aerobat/sim/truth"]);
    std::fs::copy(
        format!("{}.stack.toml", rec.display()),
        format!("{}.stack.toml", thin.display()),
    )
    .unwrap();
    let figs = dir.path().join("thin");
    let p = aerobat()
        .arg("plot")
        .arg(&thin)
        .arg("--out")
        .arg(&figs)
        .output()
        .unwrap();
    let (out, err) = text(&p);
    // THEN the four other figures are made from the estimate, and the estimator error is
    // skipped naming the missing truth topic
    assert!(p.status.success(), "{out}{err}");
    for name in ["path-xz", "motors", "z", "roll"] {
        check_figure(&figs, name);
    }
    assert!(!figs.join("estimator-error.svg").exists());
    assert!(
        err.contains("estimator-error: skipped") && err.contains("`aerobat/sim/truth`"),
        "{err}"
    );
    let z = std::fs::read_to_string(figs.join("z.svg")).unwrap();
    assert!(
        z.contains("estimate: central difference of velocity over 20 ms"),
        "the legend says how"
    );

    // WHEN a file that is not a recording is plotted THEN exit 2 naming it
    let bad = dir.path().join("bad.mcap");
    std::fs::write(&bad, "not mcap").unwrap();
    let p = aerobat()
        .arg("plot")
        .arg(&bad)
        .arg("--out")
        .arg(dir.path().join("bad"))
        .output()
        .unwrap();
    let (_, err) = text(&p);
    assert_eq!(p.status.code(), Some(2), "{err}");
    assert!(
        err.contains("bad.mcap") && err.contains("not an MCAP recording"),
        "{err}"
    );
}
