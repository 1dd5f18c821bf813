//! `binpick train`: a Mask R-CNN (intensity, concat, polarized or rgb) on a `binpick synth` data set,
//! with checkpoints, resume, a loss log and its curve. Needs the `torch` feature.

#[cfg(feature = "torch")]
use std::path::Path;
use std::path::PathBuf;

#[cfg(feature = "torch")]
use crate::commands::net::plot_loss;
use anyhow::Result;
#[cfg(feature = "torch")]
use anyhow::{Context, bail};
use clap::Args;

/// `binpick train`'s options.
#[derive(Args, Debug)]
pub struct TrainArgs {
    /// intensity, concat (I, DoLP, AoLP in one image), polarized (three backbones, attention
    /// fusion) or rgb (a colour photo: rgb.png beside each intensity.png; photometric
    /// augmentation: gamma, channel mixing, noise).
    #[arg(long)]
    arch: String,
    /// A data set as `binpick synth` writes it (coco.json, frames/); repeat to train on
    /// several as one (shards of a run, or data sets of other parts: categories are joined by
    /// name), without merging them first.
    #[arg(long, required = true)]
    dataset: Vec<PathBuf>,
    /// The weights file (.safetensors), rewritten at every checkpoint; beside it STEM.loss.csv
    /// and STEM.loss.png.
    #[arg(long)]
    out: PathBuf,
    /// Steps (one image each).
    #[arg(long, default_value_t = 3000)]
    steps: usize,
    /// Peak learning rate (Adam; warm-up, then cosine).
    #[arg(long, default_value_t = 2e-3)]
    lr: f64,
    /// Seed: initial weights, sample order, sampling, augmentation.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Train on the first N images only (over all the data sets, in order).
    #[arg(long)]
    limit: Option<usize>,
    /// Continue from the checkpoint in --out (the step it reached, its settings).
    #[arg(long, conflicts_with = "init")]
    resume: bool,
    /// Start from these weights instead of random ones (fine-tuning: a new schedule from
    /// step 0 at --lr; the architecture and categories must be the data set's; --widths,
    /// --blocks, --fpn and --canonical come from the file).
    #[arg(long, value_name = "WEIGHTS")]
    init: Option<PathBuf>,
    /// Write a checkpoint every N steps (0: only at the end).
    #[arg(long, default_value_t = 250)]
    checkpoint_every: usize,
    /// Backbone stage widths (4, multiples of 8).
    #[arg(long, default_value = "16,32,64,128")]
    widths: String,
    /// Basic blocks per stage (4; 2,2,2,2 is ResNet-18's depth).
    #[arg(long, default_value = "1,1,1,1")]
    blocks: String,
    /// FPN channels.
    #[arg(long, default_value_t = 64)]
    fpn: i64,
    /// RoIs of this side (pixels) are pooled from P4, each halving one level lower (P2..P5).
    /// torchvision's 224 suits COCO's 800-pixel images; in 640 x 480 frames it pools every box
    /// under 112 pixels from P2, the level with the least context. A new network's only.
    #[arg(long, value_name = "PX", default_value_t = 224.0)]
    canonical: f32,
    /// No flips or rotations.
    #[arg(long)]
    no_augment: bool,
    /// Train on WxH windows about random objects (e.g. 320x240 of 640x480 frames: cheaper
    /// steps; the network still segments whole images).
    #[arg(long, value_name = "WxH")]
    crop: Option<String>,
    /// Largest augmentation rotation, degrees.
    #[arg(long, default_value_t = 30.0)]
    rotate: f64,
    /// libtorch threads (default: libtorch's choice).
    #[arg(long)]
    threads: Option<i32>,
    /// Write the finished weights in F16 (half the file; checkpoints before the end stay F32,
    /// so that a resume continues from exact weights).
    #[arg(long)]
    half: bool,
    /// Print one JSON object at the end.
    #[arg(long)]
    json: bool,
}

impl TrainArgs {
    /// Runs the command.
    pub fn run(self) -> Result<()> {
        run(self)
    }
}

#[cfg(not(feature = "torch"))]
fn run(_a: TrainArgs) -> Result<()> {
    Err(crate::commands::net::no_torch())
}

/// The loss log and the curve beside a weights file.
#[cfg(feature = "torch")]
fn log_paths(out: &Path) -> (PathBuf, PathBuf) {
    let stem = out
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_else(|| "weights".into());
    let dir = out.parent().unwrap_or(Path::new("."));
    (
        dir.join(format!("{stem}.loss.csv")),
        dir.join(format!("{stem}.loss.png")),
    )
}

#[cfg(feature = "torch")]
fn list(s: &str, what: &str) -> Result<Vec<i64>> {
    let v: Vec<i64> = s
        .split(',')
        .map(|x| x.trim().parse::<i64>())
        .collect::<std::result::Result<_, _>>()
        .with_context(|| format!("--{what} `{s}`: four integers separated by commas"))?;
    if v.len() != 4 {
        bail!(
            "--{what} `{s}`: four values (one per stage), not {}",
            v.len()
        );
    }
    Ok(v)
}

#[cfg(feature = "torch")]
/// `WxH`, e.g. `320x240`.
fn parse_crop(s: &str) -> Result<(usize, usize)> {
    let (w, h) = s
        .split_once('x')
        .with_context(|| format!("--crop {s}: give WxH, e.g. 320x240"))?;
    let p = |v: &str| {
        v.trim()
            .parse::<usize>()
            .with_context(|| format!("--crop {s}: give WxH, e.g. 320x240"))
    };
    Ok((p(w)?, p(h)?))
}

#[cfg(feature = "torch")]
fn run(a: TrainArgs) -> Result<()> {
    use binpick::seg2d::net::{Arch, train as tr, weights};
    use serde_json::json;
    use std::io::Write;
    if let Some(t) = a.threads {
        if !(1..=256).contains(&t) {
            bail!("--threads {t}: 1..=256");
        }
        binpick::seg2d::net::tch::set_num_threads(t);
    }
    let arch = Arch::parse(&a.arch)?;
    let t0 = std::time::Instant::now();
    let set = tr::load_datasets(&a.dataset, arch, a.limit)?;
    let (log_csv, log_png) = log_paths(&a.out);
    let mut cfg = tr::TrainConfig {
        steps: a.steps,
        lr: a.lr,
        seed: a.seed,
        augment: !a.no_augment,
        rotate_deg: a.rotate,
        crop: a.crop.as_deref().map(parse_crop).transpose()?,
        ..Default::default()
    };
    let (mut net, start, mut history) = start_or_resume(&a, arch, &set, &mut cfg, &log_csv)?;
    if let Some(dir) = a.out.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).with_context(|| dir.display().to_string())?;
    }
    if start == 0 {
        std::fs::write(&log_csv, "step,total,rpn_obj,rpn_box,cls,bbox,mask,lr\n")
            .with_context(|| log_csv.display().to_string())?;
    }
    let mut log = std::fs::OpenOptions::new()
        .append(true)
        .open(&log_csv)
        .with_context(|| log_csv.display().to_string())?;
    eprintln!(
        "train: {} network, {} parameters, {} images, {} categories, steps {}..{}",
        arch.name(),
        net.parameter_count(),
        set.samples.len(),
        set.categories.len(),
        start,
        cfg.steps
    );
    let tty = std::io::IsTerminal::is_terminal(&std::io::stderr());
    let t_train = std::time::Instant::now();
    let total = cfg.steps;
    let mut recent: Vec<f32> = Vec::new();
    let mut write_err: Option<std::io::Error> = None;
    let datasets: Vec<String> = a.dataset.iter().map(|d| d.display().to_string()).collect();
    let dataset = match datasets.as_slice() {
        [one] => json!(one),
        many => json!(many),
    };
    let state = |step: usize| json!({"step": step, "steps": cfg.steps, "seed": cfg.seed, "lr": cfg.lr, "dataset": dataset});
    let out = a.out.clone();
    let logs = tr::train(
        &mut net,
        &set,
        &cfg,
        start,
        |l| {
            if let Err(e) = writeln!(
                log,
                "{},{},{},{},{},{},{},{}",
                l.step, l.total, l.rpn_obj, l.rpn_box, l.cls, l.bbox, l.mask, l.lr
            ) {
                write_err.get_or_insert(e);
            }
            recent.push(l.total);
            if recent.len() > 50 {
                recent.remove(0);
            }
            let mean = recent.iter().sum::<f32>() / recent.len() as f32;
            let done = l.step;
            let per = t_train.elapsed().as_secs_f64() / (done - start).max(1) as f64;
            let line = format!(
                "train {} {done}/{total} steps, loss {mean:.3} (mean of last {}), {:.0} ms/step, {:.0} s left",
                crate::common::bar(done, total),
                recent.len(),
                per * 1e3,
                per * (total - done) as f64
            );
            crate::common::progress_line(tty, &line, done, total, 50);
        },
        |n, step| {
            let p = if a.half && step == total {
                weights::Precision::F16
            } else {
                weights::Precision::F32
            };
            weights::save_as(n, &out, Some(&state(step)), p)
        },
        a.checkpoint_every,
    )?;
    if let Some(e) = write_err {
        return Err(e).with_context(|| log_csv.display().to_string());
    }
    history.extend(logs.iter().map(|l| l.total));
    plot_loss(&log_png, &history)?;
    let v = json!({
        "arch": arch.name(), "weights": a.out.display().to_string(), "steps": cfg.steps,
        "images": set.samples.len(), "parameters": net.parameter_count(),
        "train_s": t_train.elapsed().as_secs_f64(), "total_s": t0.elapsed().as_secs_f64(),
        "loss_csv": log_csv.display().to_string(), "loss_png": log_png.display().to_string(),
    });
    print_result(&a, v, &history);
    Ok(())
}

/// The totals of the first `upto` steps of a loss log (for the curve after a resume).
#[cfg(feature = "torch")]
fn read_log(path: &Path, upto: usize) -> Vec<f32> {
    std::fs::read_to_string(path)
        .unwrap_or_default()
        .lines()
        .skip(1)
        .filter_map(|l| {
            let mut it = l.split(',');
            let step: usize = it.next()?.parse().ok()?;
            let total: f32 = it.next()?.parse().ok()?;
            (step <= upto).then_some(total)
        })
        .collect()
}

/// A new network (seeded, with the widths asked for), the weights of `--init`, or, with
/// `--resume`, the checkpoint in `--out` with its step, seed, learning rate and the loss
/// history before it.
#[cfg(feature = "torch")]
fn start_or_resume(
    a: &TrainArgs,
    arch: binpick::seg2d::net::Arch,
    set: &binpick::seg2d::net::train::TrainSet,
    cfg: &mut binpick::seg2d::net::train::TrainConfig,
    log_csv: &Path,
) -> Result<(binpick::seg2d::net::MaskRcnn, usize, Vec<f32>)> {
    use binpick::seg2d::net::{MaskRcnn, NetConfig, weights};
    Ok(if a.resume {
        if !a.out.exists() {
            bail!(
                "--resume: {} does not exist yet (train without --resume first)",
                a.out.display()
            );
        }
        let (net, state) = weights::load_expecting(&a.out, arch)?;
        let state = state.with_context(|| {
            format!("{}: no training state (not a checkpoint)", a.out.display())
        })?;
        let step = state["step"]
            .as_u64()
            .context("checkpoint without `step`")? as usize;
        cfg.seed = state["seed"].as_u64().unwrap_or(cfg.seed);
        cfg.lr = state["lr"].as_f64().unwrap_or(cfg.lr);
        if step >= cfg.steps {
            bail!("--resume: the checkpoint reached step {step}; ask for more --steps than that");
        }
        let hist = read_log(log_csv, step);
        eprintln!("train: resuming at step {step} of {}", cfg.steps);
        (net, step, hist)
    } else if let Some(init) = &a.init {
        let (net, _) = weights::load_expecting(init, arch)?;
        let names = |c: &[binpick::seg2d::segment::Category]| {
            c.iter().map(|c| c.name.clone()).collect::<Vec<_>>()
        };
        if net.config().categories != set.categories {
            bail!(
                "--init {}: its categories {:?} are not the data set's {:?} (same names, same order)",
                init.display(),
                names(&net.config().categories),
                names(&set.categories)
            );
        }
        eprintln!("train: starting from {}", init.display());
        (net, 0, Vec::new())
    } else {
        binpick::seg2d::net::tch::manual_seed(a.seed as i64);
        let mut c = NetConfig::slim(arch, set.categories.clone());
        c.widths = list(&a.widths, "widths")?;
        c.blocks = list(&a.blocks, "blocks")?;
        c.fpn = a.fpn;
        if !(a.canonical.is_finite() && (16.0..=2048.0).contains(&a.canonical)) {
            bail!(
                "--canonical {}: the RoI side pooled from P4 must be 16-2048 pixels",
                a.canonical
            );
        }
        c.canonical_size = a.canonical;
        (MaskRcnn::new(c)?, 0, Vec::new())
    })
}

/// The end of a run: the loss over the first and last 100 steps, as JSON or one line.
#[cfg(feature = "torch")]
fn print_result(a: &TrainArgs, mut v: serde_json::Value, history: &[f32]) {
    let last: Vec<f32> = history.iter().rev().take(100).copied().collect();
    let first: Vec<f32> = history.iter().take(100).copied().collect();
    let mean = |v: &[f32]| v.iter().sum::<f32>() / v.len().max(1) as f32;
    v["loss_first100"] = serde_json::json!(mean(&first));
    v["loss_last100"] = serde_json::json!(mean(&last));
    if a.json {
        println!("{v}");
    } else {
        eprintln!(
            "train: loss {:.3} -> {:.3} (mean of the first and last 100 steps) -> {}",
            mean(&first),
            mean(&last),
            a.out.display()
        );
    }
}
