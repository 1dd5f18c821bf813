//! `binpick train` and the network side of `binpick segment` (`--weights`, `--attention`).
//! Without the `torch` feature these commands say how to get it.

use std::path::{Path, PathBuf};

use anyhow::Result;
#[cfg(feature = "torch")]
use anyhow::{Context, bail};
use clap::Args;

/// `binpick train`'s options.
#[derive(Args, Debug)]
pub struct TrainArgs {
    /// intensity, concat (I, DoLP, AoLP in one image) or polarized (three backbones, attention
    /// fusion).
    #[arg(long)]
    pub arch: String,
    /// A data set as `binpick synth` writes it (coco.json, frames/).
    #[arg(long)]
    pub dataset: PathBuf,
    /// The weights file (.safetensors), rewritten at every checkpoint; beside it STEM.loss.csv
    /// and STEM.loss.png.
    #[arg(long)]
    pub out: PathBuf,
    /// Steps (one image each).
    #[arg(long, default_value_t = 3000)]
    pub steps: usize,
    /// Peak learning rate (Adam; warm-up, then cosine).
    #[arg(long, default_value_t = 2e-3)]
    pub lr: f64,
    /// Seed: initial weights, sample order, sampling, augmentation.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Train on the data set's first N images only.
    #[arg(long)]
    pub limit: Option<usize>,
    /// Continue from the checkpoint in --out (the step it reached, its settings).
    #[arg(long)]
    pub resume: bool,
    /// Write a checkpoint every N steps (0: only at the end).
    #[arg(long, default_value_t = 250)]
    pub checkpoint_every: usize,
    /// Backbone stage widths (4, multiples of 8).
    #[arg(long, default_value = "16,32,64,128")]
    pub widths: String,
    /// Basic blocks per stage (4; 2,2,2,2 is ResNet-18's depth).
    #[arg(long, default_value = "1,1,1,1")]
    pub blocks: String,
    /// FPN channels.
    #[arg(long, default_value_t = 64)]
    pub fpn: i64,
    /// No flips or rotations.
    #[arg(long)]
    pub no_augment: bool,
    /// Largest augmentation rotation, degrees.
    #[arg(long, default_value_t = 30.0)]
    pub rotate: f64,
    /// libtorch threads (default: libtorch's choice).
    #[arg(long)]
    pub threads: Option<i32>,
    /// Write the finished weights in F16 (half the file; checkpoints before the end stay F32,
    /// so that a resume continues from exact weights).
    #[arg(long)]
    pub half: bool,
    /// Print one JSON object at the end.
    #[arg(long)]
    pub json: bool,
}

/// `binpick weights`' options.
#[derive(Args, Debug)]
pub struct WeightsArgs {
    /// A weights file from `binpick train`.
    pub weights: PathBuf,
    /// Rewrite it here (F32, or F16 with --half).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// With --out: store the tensors in F16 (half the file).
    #[arg(long, requires = "out")]
    pub half: bool,
    /// Print one JSON object.
    #[arg(long)]
    pub json: bool,
}

/// The loss log and the curve beside a weights file.
#[cfg(feature = "torch")]
pub fn log_paths(out: &Path) -> (PathBuf, PathBuf) {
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

#[cfg(not(feature = "torch"))]
fn no_torch() -> anyhow::Error {
    anyhow::anyhow!(
        "this binpick was built without the `torch` feature: run `eval \"$(bash scripts/setup-libtorch.sh)\"`, then `cargo build --release -p binpick --features torch`"
    )
}

/// Runs `binpick train`.
#[cfg(not(feature = "torch"))]
pub fn train(_a: TrainArgs) -> Result<()> {
    Err(no_torch())
}

/// Runs `binpick weights`.
#[cfg(not(feature = "torch"))]
pub fn weights(_a: WeightsArgs) -> Result<()> {
    Err(no_torch())
}

/// Runs `binpick weights`: describes a weights file and optionally rewrites it.
#[cfg(feature = "torch")]
pub fn weights(a: WeightsArgs) -> Result<()> {
    use binpick::seg2d::net::weights::{self, Precision};
    let (net, train, stored) = weights::load_with_precision(&a.weights)?;
    let bytes = std::fs::metadata(&a.weights)
        .with_context(|| a.weights.display().to_string())?
        .len();
    let mut v = serde_json::json!({
        "weights": a.weights.display().to_string(),
        "arch": net.config().arch.name(),
        "parameters": net.parameter_count(),
        "precision": stored.name(),
        "bytes": bytes,
        "categories": net.config().categories.iter().map(|c| &c.name).collect::<Vec<_>>(),
        "train": train,
    });
    if let Some(out) = &a.out {
        let p = if a.half {
            Precision::F16
        } else {
            Precision::F32
        };
        weights::save_as(&net, out, train.as_ref(), p)?;
        let n = std::fs::metadata(out)
            .with_context(|| out.display().to_string())?
            .len();
        v["out"] = serde_json::json!({"path": out.display().to_string(), "precision": p.name(), "bytes": n});
    }
    if a.json {
        println!("{v}");
    } else {
        println!(
            "{}: {} network, {} parameters, {} ({} bytes)",
            a.weights.display(),
            v["arch"].as_str().unwrap_or("?"),
            net.parameter_count(),
            stored.name(),
            bytes
        );
        if let Some(o) = v.get("out") {
            println!(
                "wrote {} ({}, {} bytes)",
                o["path"].as_str().unwrap_or("?"),
                o["precision"].as_str().unwrap_or("?"),
                o["bytes"]
            );
        }
    }
    Ok(())
}

/// Loads a `mask-rcnn` segmenter (for `segment --weights`).
#[cfg(not(feature = "torch"))]
pub fn segmenter(_weights: &Path) -> Result<Box<dyn binpick::seg2d::segment::Segmenter>> {
    Err(no_torch())
}

/// Segments one frame with a network and writes its attention maps (polarized only).
#[cfg(not(feature = "torch"))]
pub fn segment_with_attention(
    _weights: &Path,
    _frame: &binpick::seg2d::segment::Frame<'_>,
    _dir: &Path,
) -> Result<Vec<binpick::seg2d::segment::Instance>> {
    Err(no_torch())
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

/// Runs `binpick train`.
#[cfg(feature = "torch")]
pub fn train(a: TrainArgs) -> Result<()> {
    use binpick::seg2d::net::{Arch, MaskRcnn, NetConfig, train as tr, weights};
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
    let set = tr::load_dataset(&a.dataset, arch, a.limit)?;
    let (log_csv, log_png) = log_paths(&a.out);
    let mut cfg = tr::TrainConfig {
        steps: a.steps,
        lr: a.lr,
        seed: a.seed,
        augment: !a.no_augment,
        rotate_deg: a.rotate,
        ..Default::default()
    };
    let (mut net, start, mut history) = if a.resume {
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
        let hist = read_log(&log_csv, step);
        eprintln!("train: resuming at step {step} of {}", cfg.steps);
        (net, step, hist)
    } else {
        binpick::seg2d::net::tch::manual_seed(a.seed as i64);
        let mut c = NetConfig::slim(arch, set.categories.clone());
        c.widths = list(&a.widths, "widths")?;
        c.blocks = list(&a.blocks, "blocks")?;
        c.fpn = a.fpn;
        (MaskRcnn::new(c)?, 0, Vec::new())
    };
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
    let state = |step: usize| json!({"step": step, "steps": cfg.steps, "seed": cfg.seed, "lr": cfg.lr, "dataset": a.dataset.display().to_string()});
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
                crate::bar(done, total),
                recent.len(),
                per * 1e3,
                per * (total - done) as f64
            );
            crate::progress_line(tty, &line, done, total, 50);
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
    let last: Vec<f32> = history.iter().rev().take(100).copied().collect();
    let first: Vec<f32> = history.iter().take(100).copied().collect();
    let mean = |v: &[f32]| v.iter().sum::<f32>() / v.len().max(1) as f32;
    let v = json!({
        "arch": arch.name(), "weights": a.out.display().to_string(), "steps": cfg.steps,
        "images": set.samples.len(), "parameters": net.parameter_count(),
        "loss_first100": mean(&first), "loss_last100": mean(&last),
        "train_s": t_train.elapsed().as_secs_f64(), "total_s": t0.elapsed().as_secs_f64(),
        "loss_csv": log_csv.display().to_string(), "loss_png": log_png.display().to_string(),
    });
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

/// The loss curve: each step's total in light grey, its running mean over 50 steps in blue,
/// on a log scale.
#[cfg(feature = "torch")]
pub fn plot_loss(path: &Path, totals: &[f32]) -> Result<()> {
    let (w, h) = (640usize, 360usize);
    let (ml, mr, mt, mb) = (40usize, 10usize, 10usize, 20usize);
    let mut rgb = vec![255u8; w * h * 3];
    let put = |x: usize, y: usize, c: [u8; 3], rgb: &mut Vec<u8>| {
        if x < w && y < h {
            rgb[(y * w + x) * 3..(y * w + x) * 3 + 3].copy_from_slice(&c);
        }
    };
    let v: Vec<f32> = totals
        .iter()
        .copied()
        .filter(|x| x.is_finite() && *x > 0.0)
        .collect();
    if !v.is_empty() {
        let lo = v.iter().copied().fold(f32::INFINITY, f32::min).ln();
        let hi = v.iter().copied().fold(0.0f32, f32::max).ln().max(lo + 1e-3);
        let (pw, ph) = (w - ml - mr, h - mt - mb);
        let ypix = |x: f32| mt + ((hi - x.ln()) / (hi - lo) * (ph - 1) as f32) as usize;
        let xpix = |i: usize| ml + i * (pw - 1) / (v.len() - 1).max(1);
        // Axes and a grid line per decade.
        for y in mt..mt + ph {
            put(ml - 1, y, [0, 0, 0], &mut rgb);
        }
        for x in ml - 1..ml + pw {
            put(x, mt + ph, [0, 0, 0], &mut rgb);
        }
        let mut d = 10f32.powf((lo / std::f32::consts::LN_10).floor());
        while d.ln() <= hi {
            if d.ln() >= lo {
                let y = ypix(d);
                for x in (ml..ml + pw).step_by(3) {
                    put(x, y, [200, 200, 200], &mut rgb);
                }
            }
            d *= 10.0;
        }
        for (i, &x) in v.iter().enumerate() {
            put(xpix(i), ypix(x), [190, 190, 190], &mut rgb);
        }
        let mut prev: Option<(usize, usize)> = None;
        let mut sum = 0.0f32;
        for i in 0..v.len() {
            sum += v[i];
            if i >= 50 {
                sum -= v[i - 50];
            }
            let m = sum / (i + 1).min(50) as f32;
            let p = (xpix(i), ypix(m));
            if let Some(q) = prev {
                let n = q.0.abs_diff(p.0).max(q.1.abs_diff(p.1)).max(1);
                for k in 0..=n {
                    let x = q.0 as f32 + (p.0 as f32 - q.0 as f32) * k as f32 / n as f32;
                    let y = q.1 as f32 + (p.1 as f32 - q.1 as f32) * k as f32 / n as f32;
                    put(x as usize, y as usize, [20, 60, 200], &mut rgb);
                    put(x as usize, y as usize + 1, [20, 60, 200], &mut rgb);
                }
            }
            prev = Some(p);
        }
    }
    binpick::seg2d::image::write_rgb_png(path, w, h, &rgb)?;
    Ok(())
}

/// Loads a `mask-rcnn` segmenter (for `segment --weights`).
#[cfg(feature = "torch")]
pub fn segmenter(weights: &Path) -> Result<Box<dyn binpick::seg2d::segment::Segmenter>> {
    Ok(Box::new(binpick::seg2d::net::NetSegmenter::load(weights)?))
}

/// Segments one frame with a network and writes its attention maps as `attention_pN.png`
/// (red: intensity's weight, green: DoLP's, blue: AoLP's), scaled up to the image's size.
#[cfg(feature = "torch")]
pub fn segment_with_attention(
    weights: &Path,
    frame: &binpick::seg2d::segment::Frame<'_>,
    dir: &Path,
) -> Result<Vec<binpick::seg2d::segment::Instance>> {
    let seg = binpick::seg2d::net::NetSegmenter::load(weights)?;
    if seg.config().arch != binpick::seg2d::net::Arch::Polarized {
        bail!(
            "--attention: {} is a {} network; only the polarized one fuses by attention",
            weights.display(),
            seg.config().arch.name()
        );
    }
    let (inst, alphas) = seg.segment_with_attention(frame)?;
    std::fs::create_dir_all(dir).with_context(|| dir.display().to_string())?;
    let (w, h) = (frame.intensity.width, frame.intensity.height);
    for (l, a) in alphas.iter().enumerate() {
        let s = a.size();
        let (ah, aw) = (s[1] as usize, s[2] as usize);
        let v = binpick::seg2d::net::ops::to_vec(a)?;
        let stride = 4usize << l;
        let mut rgb = vec![0u8; w * h * 3];
        for y in 0..h {
            for x in 0..w {
                let (fx, fy) = ((x / stride).min(aw - 1), (y / stride).min(ah - 1));
                for c in 0..3 {
                    rgb[(y * w + x) * 3 + c] =
                        (v[c * ah * aw + fy * aw + fx].clamp(0.0, 1.0) * 255.0) as u8;
                }
            }
        }
        binpick::seg2d::image::write_rgb_png(
            dir.join(format!("attention_p{}.png", l + 2)),
            w,
            h,
            &rgb,
        )?;
    }
    Ok(inst)
}
