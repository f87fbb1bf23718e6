//! `aerobat graph`: the stack's dataflow (service -> topic -> service) as declared in
//! `aerobat_nodes::dataflow::DATAFLOW`, for one stack config (the ports it opens) or for
//! every config (`--all`: each conditional port with its condition), as a table or as
//! Graphviz DOT.

use crate::error::CliError;
use aerobat_messages::{Topic, TOPICS};
use aerobat_nodes::dataflow::{Lifetime, Port, DATAFLOW};
use aerobat_nodes::StackConfig;
use std::fmt::Write as _;
use std::path::PathBuf;

/// Output format of `aerobat graph`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum Format {
    /// Readable tables: each service's ports, then each topic's writers and readers.
    Text,
    /// A Graphviz digraph: services (boxes) -> topics (ellipses) -> services.
    Dot,
}

/// `aerobat graph` arguments.
#[derive(Debug, clap::Args)]
pub struct GraphArgs {
    /// Output format.
    #[arg(long, value_enum, default_value_t = Format::Text)]
    pub format: Format,
    /// Stack config whose ports are shown (the conditions resolved against it).
    #[arg(long, value_name = "FILE", default_value = "config/stack.toml")]
    pub config: PathBuf,
    /// Every port of every config, each conditional one with its condition (the config
    /// file is not read).
    #[arg(long)]
    pub all: bool,
}

/// Which ports are shown: those a config opens, or all.
#[derive(Clone, Copy)]
enum Scope<'a> {
    Config(&'a StackConfig),
    All,
}

impl Scope<'_> {
    fn shows(self, p: &Port) -> bool {
        match self {
            Scope::Config(c) => p.opened_by(c),
            Scope::All => true,
        }
    }

    /// The note after a shown port: its conditions (all) or only its lifetime (config).
    fn note(self, p: &Port) -> String {
        match self {
            Scope::All => p.conditions(),
            Scope::Config(_) if p.lifetime == Lifetime::Start => "at start only".into(),
            Scope::Config(_) => String::new(),
        }
    }
}

/// Runs `aerobat graph`; the text to print.
pub fn run(args: &GraphArgs) -> Result<String, CliError> {
    let cfg;
    let (scope, title) = if args.all {
        (Scope::All, "every config".to_string())
    } else {
        cfg = crate::stack::read_config(&args.config)?;
        (Scope::Config(&cfg), format!("`{}`", args.config.display()))
    };
    Ok(match args.format {
        Format::Text => text(scope, &title),
        Format::Dot => dot(scope, &title),
    })
}

/// The services that write (`writes`) or read `topic` with a shown port, each with the
/// port (for its note).
fn users(scope: Scope<'_>, topic: &Topic, writes: bool) -> Vec<(&'static str, &'static Port)> {
    DATAFLOW
        .iter()
        .filter_map(|s| {
            let ports = if writes { s.writes } else { s.reads };
            ports
                .iter()
                .find(|p| p.is_on(topic) && scope.shows(p))
                .map(|p| (s.service, p))
        })
        .collect()
}

fn text(scope: Scope<'_>, title: &str) -> String {
    let mut out = String::new();
    let _ = writeln!(out, "Dataflow of {title}: writer -> topic -> readers\n");
    // `*`: a port only some configs open (listed below); `^`: open only while the
    // service starts
    let names = |v: Vec<(&str, &Port)>| -> String {
        if v.len() == DATAFLOW.len() && v.iter().all(|(_, p)| plain(p)) {
            return "every service".into();
        }
        if v.is_empty() {
            return "-".into();
        }
        let mark = |p: &Port| match (p.lifetime, scope) {
            (Lifetime::Start, _) => "^",
            (_, Scope::All) if !p.only_if.is_empty() => "*",
            _ => "",
        };
        v.iter()
            .map(|(n, p)| format!("{n}{}", mark(p)))
            .collect::<Vec<_>>()
            .join(", ")
    };
    let _ = writeln!(out, "{:<26} {:<14} read by", "topic", "written by");
    for t in TOPICS {
        let line = format!(
            "{:<26} {:<14} {}",
            t.service,
            names(users(scope, t, true)),
            names(users(scope, t, false))
        );
        let _ = writeln!(out, "{}", line.trim_end());
    }
    let _ = writeln!(
        out,
        "\n-  no service (missions and commands come from the command line: `aerobat fly`,\n   `mission`, `land`, `hold`, `disarm`; the gateway's only with `gateway.commands`)"
    );
    let _ = writeln!(out, "^  only while the service starts");
    if matches!(scope, Scope::All) {
        let _ = writeln!(out, "*  only with some configs:");
        for s in DATAFLOW.iter() {
            let ports = s.reads.iter().map(|p| ("reads", p));
            for (dir, p) in ports.chain(s.writes.iter().map(|p| ("writes", p))) {
                if !p.only_if.is_empty() {
                    let _ = writeln!(
                        out,
                        "   {:<10} {dir:<6} {:<26} if {}",
                        s.service,
                        p.topic.service,
                        p.conditions()
                    );
                }
            }
        }
    }
    out
}

/// Always open, for the whole run.
fn plain(p: &Port) -> bool {
    p.only_if.is_empty() && p.lifetime == Lifetime::Running
}

/// DOT string literal of `s` (the names hold no quote or backslash, escaped anyway).
fn quoted(s: &str) -> String {
    format!("\"{}\"", s.replace('\\', "\\\\").replace('"', "\\\""))
}

fn dot(scope: Scope<'_>, title: &str) -> String {
    let mut out = String::new();
    let _ = writeln!(out, "digraph aerobat {{");
    let _ = writeln!(out, "  label={};", quoted(&format!("Aerobat dataflow: {title}")));
    let _ = writeln!(out, "  rankdir=LR;");
    for s in DATAFLOW.iter() {
        let _ = writeln!(out, "  {} [shape=box, style=bold];", quoted(s.service));
    }
    for t in TOPICS {
        let _ = writeln!(out, "  {} [shape=ellipse];", quoted(t.service));
    }
    // a conditional port is a dashed edge labelled with its condition
    let attrs = |p: &Port| {
        let note = scope.note(p);
        if note.is_empty() {
            String::new()
        } else {
            format!(" [style=dashed, label={}]", quoted(&note))
        }
    };
    for s in DATAFLOW.iter() {
        for p in s.writes.iter().filter(|p| scope.shows(p)) {
            let _ = writeln!(
                out,
                "  {} -> {}{};",
                quoted(s.service),
                quoted(p.topic.service),
                attrs(p)
            );
        }
        for p in s.reads.iter().filter(|p| scope.shows(p)) {
            let _ = writeln!(
                out,
                "  {} -> {}{};",
                quoted(p.topic.service),
                quoted(s.service),
                attrs(p)
            );
        }
    }
    let _ = writeln!(out, "}}");
    out
}
