//! `stereopolicy compare`: evaluations side by side. Runs are named `NAME=PATH`; runs with one
//! name are one method's training seeds. It prints each run's success, each method's mean and
//! spread over its runs, and for every two methods the paired per-seed counts with the exact
//! McNemar test (run i of one method against run i of the other, then pooled over those pairs)
//! and the difference of the means with its standard error over the paired runs. With `--out`
//! it writes compare.md, compare.json and success.png/.svg (bars with a dot per run).

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use anyhow::{Context, bail};
use serde::Serialize;
use sp_eval::EvalReport;
use sp_eval::paired::{PairedCounts, format_p};

use crate::study::runner::mean_and_spread;

#[derive(clap::Args)]
pub struct CompareArgs {
    /// Evaluations as NAME=PATH, PATH an `eval --out` folder or its results.json (a bare PATH is
    /// named by itself). Runs of one NAME are one method's training seeds, paired with another
    /// method's runs in the order given.
    #[arg(required = true, num_args = 1..)]
    runs: Vec<String>,
    /// Also write compare.md, compare.json and success.png / success.svg here.
    #[arg(long)]
    out: Option<PathBuf>,
    /// The chart's title.
    #[arg(long, default_value = "success per method, a dot per run")]
    title: String,
}

/// One evaluation, as read.
#[derive(Debug, Serialize)]
struct Run {
    method: String,
    path: PathBuf,
    #[serde(skip)]
    report: EvalReport,
    success_rate: f64,
    stderr: f64,
    episodes: usize,
}

/// One method's runs.
#[derive(Debug, Serialize)]
struct Method {
    name: String,
    /// Indices into the runs.
    runs: Vec<usize>,
    mean: f64,
    /// Sample standard deviation of the runs' success (0 for one run).
    spread: f64,
}

#[derive(Debug, Serialize)]
struct Counts {
    both: usize,
    first_only: usize,
    second_only: usize,
    neither: usize,
    mcnemar_p: f64,
}

impl From<PairedCounts> for Counts {
    fn from(c: PairedCounts) -> Self {
        Self {
            both: c.both,
            first_only: c.first_only,
            second_only: c.second_only,
            neither: c.neither,
            mcnemar_p: c.mcnemar_p(),
        }
    }
}

/// Two methods compared run by run.
#[derive(Debug, Serialize)]
struct Pair {
    first: String,
    second: String,
    /// Run i of each, in order; empty when the methods have different numbers of runs.
    per_run: Vec<Counts>,
    pooled: Option<Counts>,
    /// Mean over the paired runs of (first - second) success, and its standard error over them
    /// (none for one pair).
    mean_difference: Option<f64>,
    difference_stderr: Option<f64>,
    /// Why the runs were not paired, when they were not.
    #[serde(skip_serializing_if = "Option::is_none")]
    unpaired: Option<String>,
}

#[derive(Debug, Serialize)]
struct Comparison {
    runs: Vec<Run>,
    methods: Vec<Method>,
    pairs: Vec<Pair>,
}

pub fn run(args: CompareArgs) -> anyhow::Result<()> {
    let runs = args
        .runs
        .iter()
        .map(|spec| read_run(spec))
        .collect::<anyhow::Result<Vec<_>>>()?;
    let comparison = compare(runs)?;
    let text = markdown(&comparison);
    println!("{text}");
    if let Some(out) = &args.out {
        std::fs::create_dir_all(out).with_context(|| format!("creating {}", out.display()))?;
        sp_io::write_bytes_atomically(&out.join("compare.md"), text.as_bytes())?;
        sp_io::write_bytes_atomically(
            &out.join("compare.json"),
            serde_json::to_string_pretty(&comparison)?.as_bytes(),
        )?;
        chart(&out.join("success"), &args.title, &comparison)?;
        println!("wrote {}/compare.md, compare.json, success.png", out.display());
    }
    Ok(())
}

/// `NAME=PATH` (or a bare `PATH`) read as a run.
fn read_run(spec: &str) -> anyhow::Result<Run> {
    let (method, path) = match spec.split_once('=') {
        Some((name, path)) if !name.is_empty() && !name.contains('/') => (name.to_string(), path),
        _ => (spec.to_string(), spec),
    };
    let path = Path::new(path);
    if !path.exists() {
        bail!(
            "run `{method}`: no such folder or file {} (give an `eval --out` folder or its results.json)",
            path.display()
        );
    }
    let file = if path.is_dir() {
        path.join("results.json")
    } else {
        path.to_path_buf()
    };
    let text = std::fs::read_to_string(&file).with_context(|| {
        format!(
            "run `{method}`: reading {} (give an `eval --out` folder or its results.json)",
            file.display()
        )
    })?;
    let report: EvalReport = serde_json::from_str(&text)
        .with_context(|| format!("run `{method}`: {} is not an eval results.json", file.display()))?;
    if report.episodes.is_empty() {
        bail!("run `{method}`: {} holds no episodes", file.display());
    }
    Ok(Run {
        method,
        path: file,
        success_rate: report.success_rate,
        stderr: report.stderr,
        episodes: report.episodes.len(),
        report,
    })
}

fn compare(runs: Vec<Run>) -> anyhow::Result<Comparison> {
    let mut methods: Vec<Method> = Vec::new();
    for (i, run) in runs.iter().enumerate() {
        match methods.iter_mut().find(|m| m.name == run.method) {
            Some(method) => method.runs.push(i),
            None => methods.push(Method {
                name: run.method.clone(),
                runs: vec![i],
                mean: 0.0,
                spread: 0.0,
            }),
        }
    }
    for method in &mut methods {
        let rates: Vec<f64> = method.runs.iter().map(|&i| runs[i].success_rate).collect();
        (method.mean, method.spread) = mean_and_spread(&rates);
    }
    let mut pairs = Vec::new();
    for (a, first) in methods.iter().enumerate() {
        for second in &methods[a + 1..] {
            pairs.push(pair(&runs, first, second)?);
        }
    }
    Ok(Comparison { runs, methods, pairs })
}

fn pair(runs: &[Run], first: &Method, second: &Method) -> anyhow::Result<Pair> {
    let mut pair = Pair {
        first: first.name.clone(),
        second: second.name.clone(),
        per_run: Vec::new(),
        pooled: None,
        mean_difference: None,
        difference_stderr: None,
        unpaired: None,
    };
    if first.runs.len() != second.runs.len() {
        pair.unpaired = Some(format!(
            "{} runs against {}: runs pair in order, so both need as many",
            first.runs.len(),
            second.runs.len()
        ));
        return Ok(pair);
    }
    let mut counts = Vec::new();
    for (&i, &j) in first.runs.iter().zip(&second.runs) {
        let c = PairedCounts::of(&runs[i].report, &runs[j].report).with_context(|| {
            format!(
                "pairing {} with {}",
                runs[i].path.display(),
                runs[j].path.display()
            )
        })?;
        counts.push(c);
    }
    let differences: Vec<f64> = first
        .runs
        .iter()
        .zip(&second.runs)
        .map(|(&i, &j)| runs[i].success_rate - runs[j].success_rate)
        .collect();
    let (mean, spread) = mean_and_spread(&differences);
    pair.mean_difference = Some(mean);
    pair.difference_stderr = (differences.len() > 1).then(|| spread / (differences.len() as f64).sqrt());
    pair.pooled = Some(PairedCounts::pooled(&counts).into());
    pair.per_run = counts.into_iter().map(Counts::from).collect();
    Ok(pair)
}

fn percent(rate: f64) -> String {
    format!("{:.0}%", 100.0 * rate)
}

fn markdown(c: &Comparison) -> String {
    let mut t = String::from(
        "| method | runs | success per run (+- s.e.) | mean | spread over runs |\n|---|---|---|---|---|\n",
    );
    for m in &c.methods {
        let per_run: Vec<String> = m
            .runs
            .iter()
            .map(|&i| {
                let r = &c.runs[i];
                format!("{} +- {:.1}", percent(r.success_rate), 100.0 * r.stderr)
            })
            .collect();
        let spread = match m.runs.len() {
            1 => "-".to_string(),
            _ => format!("{:.1} points", 100.0 * m.spread),
        };
        let _ = writeln!(
            t,
            "| {} | {} | {} | **{}** | {spread} |",
            m.name,
            m.runs.len(),
            per_run.join(", "),
            percent(m.mean)
        );
    }
    if c.pairs.is_empty() {
        return t;
    }
    t.push_str(
        "\nPaired by episode seed (both / first only / second only / neither; exact McNemar p on the discordant episodes):\n\n\
         | first | second | run | both | first only | second only | neither | McNemar p |\n|---|---|---|---|---|---|---|---|\n",
    );
    for p in &c.pairs {
        if let Some(why) = &p.unpaired {
            let _ = writeln!(t, "| {} | {} | not paired: {why} | | | | | |", p.first, p.second);
            continue;
        }
        let rows = p
            .per_run
            .iter()
            .enumerate()
            .map(|(i, counts)| (format!("{}", i + 1), counts))
            .chain(
                p.pooled
                    .iter()
                    .filter(|_| p.per_run.len() > 1)
                    .map(|counts| (format!("pooled over {}", p.per_run.len()), counts)),
            );
        for (run, k) in rows {
            let _ = writeln!(
                t,
                "| {} | {} | {run} | {} | {} | {} | {} | {} |",
                p.first,
                p.second,
                k.both,
                k.first_only,
                k.second_only,
                k.neither,
                format_p(k.mcnemar_p)
            );
        }
    }
    t.push('\n');
    for p in &c.pairs {
        if let Some(mean) = p.mean_difference {
            let stderr = p.difference_stderr.map_or(String::new(), |s| {
                format!(" +- {:.1} (s.e. over {} paired runs)", 100.0 * s, p.per_run.len())
            });
            let _ = writeln!(
                t,
                "{} minus {}: {:+.1} points{stderr}.",
                p.first,
                p.second,
                100.0 * mean
            );
        }
    }
    t
}

fn chart(stem: &Path, title: &str, c: &Comparison) -> anyhow::Result<()> {
    use crate::figure::{Bar, PALETTE, success_bars};
    let bars: Vec<Bar> = c
        .methods
        .iter()
        .enumerate()
        .map(|(i, m)| {
            let rates: Vec<f64> = m.runs.iter().map(|&r| c.runs[r].success_rate).collect();
            let stderr = match rates.len() {
                1 => c.runs[m.runs[0]].stderr,
                n => m.spread / (n as f64).sqrt(),
            };
            Bar {
                label: m.name.clone(),
                rate: m.mean,
                stderr,
                colour: PALETTE[1 + i % (PALETTE.len() - 1)],
                runs: if rates.len() > 1 { rates } else { Vec::new() },
            }
        })
        .collect();
    success_bars(stem, title, &bars)
}

#[cfg(test)]
mod tests {
    use super::*;
    use sp_eval::EpisodeResult;

    /// An eval folder holding results.json with `successes` over seeds 0..n.
    fn eval_dir(root: &Path, name: &str, successes: &[bool]) -> PathBuf {
        let dir = root.join(name);
        std::fs::create_dir_all(&dir).unwrap();
        let episodes = successes
            .iter()
            .enumerate()
            .map(|(seed, &success)| EpisodeResult {
                seed: seed as u64,
                success,
                steps: 10,
                stage: None,
            })
            .collect();
        let report = EvalReport::from_episodes(episodes, &[], 1.0);
        std::fs::write(dir.join("results.json"), serde_json::to_string(&report).unwrap()).unwrap();
        dir
    }

    #[test]
    fn methods_group_their_runs_and_pair_in_order() {
        let root = std::env::temp_dir().join(format!("sp-compare-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&root);
        let (t, f) = (true, false);
        let a1 = eval_dir(&root, "a1", &[t, t, t, f]);
        let a2 = eval_dir(&root, "a2", &[t, t, f, f]);
        let b1 = eval_dir(&root, "b1", &[t, f, f, f]);
        let b2 = eval_dir(&root, "b2", &[f, t, f, t]);
        let spec = |name: &str, dir: &Path| format!("{name}={}", dir.display());
        let runs = [spec("a", &a1), spec("b", &b1), spec("a", &a2), spec("b", &b2)]
            .iter()
            .map(|s| read_run(s))
            .collect::<anyhow::Result<Vec<_>>>()
            .unwrap();
        let c = compare(runs).unwrap();
        assert_eq!(c.methods.len(), 2);
        assert_eq!(c.methods[0].runs, [0, 2]);
        assert!((c.methods[0].mean - 0.625).abs() < 1e-12);
        assert!((c.methods[1].mean - 0.375).abs() < 1e-12);
        let p = &c.pairs[0];
        // a1 against b1: both on 0, a only on 1 and 2; a2 against b2: both on 1, a only on 0,
        // b only on 3
        assert_eq!(
            p.per_run
                .iter()
                .map(|k| (k.both, k.first_only, k.second_only))
                .collect::<Vec<_>>(),
            [(1, 2, 0), (1, 1, 1)]
        );
        let pooled = p.pooled.as_ref().unwrap();
        assert_eq!((pooled.first_only, pooled.second_only), (3, 1));
        assert!((pooled.mcnemar_p - 0.625).abs() < 1e-12);
        assert!((p.mean_difference.unwrap() - 0.25).abs() < 1e-12);
        let text = markdown(&c);
        assert!(
            text.contains("pooled over 2") && text.contains("a minus b: +25.0 points"),
            "{text}"
        );
        chart(&root.join("success"), "test", &c).unwrap();
        assert!(root.join("success.png").is_file());
        let _ = std::fs::remove_dir_all(&root);
    }

    #[test]
    fn unreadable_and_unpaired_runs_are_named() {
        let root = std::env::temp_dir().join(format!("sp-compare-bad-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&root);
        let e = read_run(&format!("x={}", root.join("missing").display()))
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("run `x`: no such folder or file") && e.contains("missing"),
            "{e}"
        );
        std::fs::create_dir_all(&root).unwrap();
        std::fs::write(root.join("results.json"), "{}").unwrap();
        let e = format!("{:#}", read_run(&format!("y={}", root.display())).unwrap_err());
        assert!(e.contains("not an eval results.json"), "{e}");
        let four = eval_dir(&root, "four", &[true; 4]);
        let three = eval_dir(&root, "three", &[true; 3]);
        let runs = vec![
            read_run(&format!("a={}", four.display())).unwrap(),
            read_run(&format!("b={}", three.display())).unwrap(),
        ];
        let e = format!("{:#}", compare(runs).unwrap_err());
        assert!(
            e.contains("same episode seeds") && e.contains("4 episodes"),
            "{e}"
        );
        let runs = vec![
            read_run(&format!("a={}", four.display())).unwrap(),
            read_run(&format!("a={}", four.display())).unwrap(),
            read_run(&format!("b={}", four.display())).unwrap(),
        ];
        let c = compare(runs).unwrap();
        assert!(
            c.pairs[0]
                .unpaired
                .as_deref()
                .unwrap()
                .contains("2 runs against 1")
        );
        let _ = std::fs::remove_dir_all(&root);
    }
}
