//! README's "Layout" drawing against the crate graph cargo itself reports: every
//! dependency edge it draws exists, every edge between the workspace's packages is drawn,
//! and each package is drawn below everything it depends on.

use std::collections::{BTreeMap, BTreeSet};
use std::path::Path;
use std::process::Command;

/// `package -> its direct normal dependencies inside the workspace`, short names.
type Graph = BTreeMap<String, BTreeSet<String>>;

/// A package name as the drawing writes it: without the `aerobat-` prefix (the
/// command-line package `aerobat` keeps its name).
fn short(name: &str) -> String {
    name.strip_prefix("aerobat-").unwrap_or(name).to_string()
}

/// The standard output of the cargo running these tests, called with `args` in the
/// workspace root; a failure is reported with cargo's own message.
fn cargo(args: &[&str]) -> Vec<u8> {
    let cargo = std::env::var("CARGO").unwrap_or_else(|_| "cargo".into());
    let out = Command::new(cargo)
        .args(args)
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .output()
        .unwrap_or_else(|e| panic!("cargo {}: {e}", args.join(" ")));
    assert!(
        out.status.success(),
        "cargo {} failed: {}",
        args.join(" "),
        String::from_utf8_lossy(&out.stderr)
    );
    out.stdout
}

/// The workspace graph from `cargo metadata` (the source `cargo tree` reads): normal
/// dependencies only (not dev- or build-dependencies), between workspace packages.
fn cargo_graph() -> Graph {
    let out = cargo(&["metadata", "--format-version", "1", "--no-deps", "--offline"]);
    let meta: serde_json::Value = serde_json::from_slice(&out).expect("cargo metadata JSON");
    let packages = meta["packages"].as_array().expect("packages");
    let members: BTreeSet<String> = packages
        .iter()
        .map(|p| p["name"].as_str().expect("name").to_string())
        .collect();
    let mut g = Graph::new();
    for p in packages {
        let deps = p["dependencies"]
            .as_array()
            .expect("dependencies")
            .iter()
            .filter(|d| d["kind"].is_null())
            .map(|d| d["name"].as_str().expect("dependency name").to_string())
            .filter(|d| members.contains(d))
            .map(|d| short(&d))
            .collect();
        g.insert(short(p["name"].as_str().unwrap()), deps);
    }
    g
}

/// The drawing: the first ```text block after `## Layout`, one package a line,
/// `NAME <- DEP, DEP, ...` (or `NAME` alone; a line ending in `,` goes on on the next),
/// anything after `#` a comment. Returns the
/// graph and the packages in drawing order; a line that does not parse is an error
/// naming it.
fn drawn(readme: &str) -> Result<(Graph, Vec<String>), String> {
    let section = readme
        .split("\n## Layout")
        .nth(1)
        .ok_or("README has no `## Layout` section")?;
    let block = section
        .split("```text\n")
        .nth(1)
        .and_then(|b| b.split("\n```").next())
        .ok_or("`## Layout` has no ```text block")?;
    let mut g = Graph::new();
    let mut order = Vec::new();
    // a line ending in `,` goes on on the next one
    let mut joined: Vec<(usize, String)> = Vec::new();
    let mut open = false;
    for (i, raw) in block.lines().enumerate() {
        let text = raw.split('#').next().unwrap_or("").trim();
        match joined.last_mut() {
            Some((_, last)) if open => {
                last.push(' ');
                last.push_str(text);
            }
            _ if text.is_empty() => {}
            _ => joined.push((i, text.to_string())),
        }
        open = text.ends_with(',');
    }
    for (i, line) in &joined {
        let (i, line) = (*i, line.as_str());
        let (name, deps) = match line.split_once("<-") {
            Some((n, d)) => (n.trim(), d),
            None => (line, ""),
        };
        let valid = |s: &str| !s.is_empty() && s.chars().all(|c| c.is_ascii_alphanumeric() || c == '-');
        if !valid(name) {
            return Err(format!(
                "drawing line {}: `{line}`: no package name before `<-`",
                i + 1
            ));
        }
        let deps: BTreeSet<String> = deps
            .split(',')
            .map(str::trim)
            .filter(|d| !d.is_empty())
            .map(str::to_string)
            .collect();
        if let Some(bad) = deps.iter().find(|d| !valid(d)) {
            return Err(format!("drawing line {}: `{bad}` is not a package name", i + 1));
        }
        if g.insert(name.to_string(), deps).is_some() {
            return Err(format!("drawing line {}: `{name}` is drawn twice", i + 1));
        }
        order.push(name.to_string());
    }
    Ok((g, order))
}

/// What differs between the drawing and cargo's graph, one line each (empty: equal).
fn differences(drawing: &Graph, order: &[String], cargo: &Graph) -> Vec<String> {
    let mut d = Vec::new();
    for name in cargo.keys().filter(|n| !drawing.contains_key(*n)) {
        d.push(format!("`{name}` is a workspace package the drawing leaves out"));
    }
    for name in drawing.keys().filter(|n| !cargo.contains_key(*n)) {
        d.push(format!("`{name}` is drawn but is no workspace package"));
    }
    for (name, deps) in drawing {
        let Some(real) = cargo.get(name) else { continue };
        for dep in deps.difference(real) {
            d.push(format!(
                "`{name} <- {dep}` is drawn, but {name} does not depend on {dep}"
            ));
        }
        for dep in real.difference(deps) {
            d.push(format!(
                "`{name}` depends on `{dep}`, which the drawing does not show"
            ));
        }
    }
    let pos: BTreeMap<&str, usize> = order.iter().enumerate().map(|(i, n)| (n.as_str(), i)).collect();
    for (i, name) in order.iter().enumerate() {
        for dep in &drawing[name] {
            if pos.get(dep.as_str()).is_some_and(|&j| j > i) {
                d.push(format!("`{name}` is drawn above `{dep}`, which it depends on"));
            }
        }
    }
    d
}

#[test]
fn readme_layout_drawing_is_the_crate_graph_cargo_reports() {
    // GIVEN README's drawing and the graph `cargo metadata` gives for the workspace
    let readme = std::fs::read_to_string(Path::new(env!("CARGO_MANIFEST_DIR")).join("README.md")).unwrap();
    let (drawing, order) = drawn(&readme).unwrap_or_else(|e| panic!("README.md: {e}"));
    let cargo = cargo_graph();
    assert!(
        cargo.len() > 10,
        "cargo metadata lists only {} packages",
        cargo.len()
    );
    // WHEN they are compared edge by edge
    let d = differences(&drawing, &order, &cargo);
    // THEN they agree, and each package is drawn below what it depends on
    assert!(
        d.is_empty(),
        "README.md's Layout drawing is not the crate graph:\n  {}",
        d.join("\n  ")
    );
}

#[test]
fn the_comparison_sees_a_missing_an_extra_and_a_misplaced_edge() {
    // GIVEN a graph and three drawings of it, each wrong in one way
    let text = |block: &str| format!("# x\n\n## Layout\n\ntext\n\n```text\n{block}\n```\n");
    let cargo: Graph = [
        ("math", vec![]),
        ("model", vec!["math"]),
        ("nodes", vec!["math", "model"]),
    ]
    .into_iter()
    .map(|(n, d)| (n.to_string(), d.into_iter().map(str::to_string).collect()))
    .collect();
    let check = |block: &str| {
        let (g, order) = drawn(&text(block)).unwrap();
        differences(&g, &order, &cargo)
    };
    // WHEN each is compared; THEN the right one passes and each wrong one is named
    assert!(check("math\nmodel <- math   # the model\nnodes <- math,\n         model").is_empty());
    let missing = check("math\nmodel <- math\nnodes <- model");
    assert_eq!(
        missing,
        ["`nodes` depends on `math`, which the drawing does not show"]
    );
    let extra = check("math <- model\nmodel <- math\nnodes <- math, model");
    assert!(
        extra.iter().any(|l| l.contains("`math <- model` is drawn")),
        "{extra:?}"
    );
    let upside_down = check("nodes <- math, model\nmodel <- math\nmath");
    assert!(
        upside_down
            .iter()
            .any(|l| l.contains("`nodes` is drawn above `math`")),
        "{upside_down:?}"
    );
    let left_out = check("math\nmodel <- math");
    assert_eq!(
        left_out,
        ["`nodes` is a workspace package the drawing leaves out"]
    );
    assert!(drawn(&text("math\n<- model")).is_err());
}

/// The crates `cargo tree` says package `p` builds with (normal dependencies, its own
/// features only), one name each.
fn built_with(p: &str) -> BTreeSet<String> {
    let out = cargo(&["tree", "--offline", "-p", p, "-e", "normal", "--prefix", "none"]);
    String::from_utf8_lossy(&out)
        .lines()
        .filter_map(|l| l.split_whitespace().next())
        .map(str::to_string)
        .collect()
}

#[test]
fn only_the_users_of_minimum_time_build_the_optimiser() {
    // GIVEN the optimiser's QP solver (clarabel), behind the planner's feature `optimiser`
    let solver = "clarabel";
    // WHEN cargo resolves each package alone
    // THEN the figures, the conversions and the in-process simulator build without it
    for p in ["aerobat-plot", "aerobat-convert", "aerobat-flight"] {
        let deps = built_with(p);
        assert!(deps.contains("aerobat-planner"), "{p}: {deps:?}");
        assert!(!deps.contains(solver), "{p} pulls in the optimiser ({solver})");
    }
    // AND the planner node and the CLI, which plan minimum time, do (the check sees it)
    for p in ["aerobat-nodes", "aerobat"] {
        assert!(built_with(p).contains(solver), "{p} builds without {solver}");
    }
}
