// experiment harness (not committed)
use skinfit_cli::io::{read_source, ReadOptions};
use skinfit_core::*;
use std::path::PathBuf;
fn main() {
    let a: Vec<String> = std::env::args().collect();
    let path = PathBuf::from(&a[1]);
    let bones: usize = a[2].parse().unwrap();
    let seeds: Vec<u64> = a[3].split(',').map(|x| x.parse().unwrap()).collect();
    let mut ro = ReadOptions::default();
    if path.extension().unwrap() == "pc2" {
        ro.mesh = Some(path.with_extension("obj"));
    }
    let src = read_source(&[path.clone()], &ro).unwrap();
    let anim = &src.groups[0].animation;
    if std::env::var("RANK").is_ok() {
        for tol in [1e-4, 1e-3, 3e-3, 1e-2] {
            let b = basis::Basis::new(anim, tol, 0);
            println!(
                "N {} P {} tol {tol}: rank {}",
                anim.num_vertices(),
                anim.num_frames(),
                b.rank
            );
        }
        return;
    }
    if std::env::var("TRUTH").is_ok() {
        let raw = std::fs::read("/tmp/tree_T.bin").unwrap();
        let f: Vec<f64> = raw
            .chunks(8)
            .map(|c| f64::from_le_bytes(c.try_into().unwrap()))
            .collect();
        let pc = anim.num_frames();
        let mut tf = vec![];
        for p in 0..pc {
            for b in 0..bones {
                let o = (p * bones + b) * 12;
                let m = nalgebra::Matrix3::new(
                    f[o],
                    f[o + 1],
                    f[o + 2],
                    f[o + 4],
                    f[o + 5],
                    f[o + 6],
                    f[o + 8],
                    f[o + 9],
                    f[o + 10],
                );
                let t = nalgebra::Vector3::new(f[o + 3], f[o + 7], f[o + 11]);
                tf.push(BoneTransform::new(m, t));
            }
        }
        let mut s = Skinning {
            num_bones: bones,
            transforms: tf,
            weights: Weights::zeros(anim.num_vertices(), 4),
        };
        weights::update(anim, &mut s, 4, None);
        println!(
            "truth bones + weights::update E {:.6}",
            2.0 * metrics::measure_fit(anim, &s).metrics.erms_diag
        );
        let opts = FitOptions {
            bones,
            ..FitOptions::default()
        };
        let r = fit_from(anim, &opts, s, &|_| {}).unwrap();
        println!(
            "then reduced E {:.6} {:?}",
            2.0 * metrics::measure_fit(anim, &r.skinning).metrics.erms_diag,
            r.stops
        );
        return;
    }
    if let Ok(tries) = std::env::var("RELOC") {
        let tries: usize = tries.parse().unwrap();
        for &seed in &seeds {
            let t = std::time::Instant::now();
            let opts = FitOptions {
                bones,
                seed,
                ..FitOptions::default()
            };
            let mut cur = fit(anim, &opts, None, &|_| {}).unwrap().skinning;
            let mut ecur = fit::squared_error(anim, &cur);
            let e0 = ecur;
            let mut its = 0;
            for _ in 0..tries {
                let b = if std::env::var("RC").is_ok() {
                    let basis = basis::Basis::new(anim, 1e-4, seed);
                    let cost = weights::removal_costs(anim, &basis, &cur, 4);
                    (0..bones)
                        .min_by(|&x, &y| cost[x].total_cmp(&cost[y]))
                        .unwrap()
                } else {
                    relocation::most_redundant_bone(anim, &cur).unwrap()
                };
                let mut s = cur.clone();
                let err = fit::vertex_squared_errors(anim, &s);
                linear::seed_bone(anim, &mut s, b, &err);
                bones::update(anim, &mut s, BoneModel::Rigid, 8).unwrap();
                let o = FitOptions {
                    bones,
                    seed,
                    relocations: 0,
                    ..FitOptions::default()
                };
                let r = fit_from(anim, &o, s, &|_| {}).unwrap();
                its += r.history.len();
                let e = fit::squared_error(anim, &r.skinning);
                println!(
                    "  reloc bone {b}: {:.4} -> {:.4}",
                    2.0 * metrics::measure_fit(anim, &cur).metrics.erms_diag,
                    2.0 * metrics::measure_fit(anim, &r.skinning).metrics.erms_diag
                );
                if e < ecur {
                    cur = r.skinning;
                    ecur = e;
                } else if std::env::var("GOON").is_err() {
                    break;
                }
            }
            let e = 2.0 * metrics::measure_fit(anim, &cur).metrics.erms_diag;
            println!(
                "reloc seed {seed} E {e:.4} (gain {:.3}) iters {its} {:.1}s",
                ecur / e0,
                t.elapsed().as_secs_f64()
            );
        }
        return;
    }
    if let Ok(extra) = std::env::var("PRUNE") {
        let extra: usize = extra.parse().unwrap();
        for &seed in &seeds {
            let t = std::time::Instant::now();
            let basis = basis::Basis::new(anim, 1e-4, seed);
            let opts = FitOptions {
                bones: bones + extra,
                seed,
                ..FitOptions::default()
            };
            let opts = FitOptions {
                relocations: 0,
                swap_stage: false,
                ..opts
            };
            let mut cur = fit(anim, &opts, None, &|_| {}).unwrap().skinning;
            let mut its = 0;
            while cur.num_bones > bones {
                let nb = cur.num_bones;
                let b = if std::env::var("RED").is_ok() {
                    relocation::most_redundant_bone(anim, &cur).unwrap()
                } else {
                    let costs: Vec<f64> = (0..nb)
                        .map(|b| {
                            let mut s = drop_bone(&cur, b);
                            weights::update_reduced(anim, &basis, &mut s, 4, None, false);
                            reduced::update_rigid(anim, &basis, &mut s, 0)
                        })
                        .collect();
                    (0..nb)
                        .min_by(|&x, &y| costs[x].total_cmp(&costs[y]))
                        .unwrap()
                };
                let mut s = drop_bone(&cur, b);
                weights::update_reduced(anim, &basis, &mut s, 4, None, false);
                let o = FitOptions {
                    bones: nb - 1,
                    seed,
                    relocations: if nb - 1 == bones { 1 } else { 0 },
                    swap_stage: nb - 1 == bones,
                    ..FitOptions::default()
                };
                let r = fit_from(anim, &o, s, &|_| {}).unwrap();
                its += r.history.len();
                cur = r.skinning;
            }
            let e = 2.0 * metrics::measure_fit(anim, &cur).metrics.erms_diag;
            println!(
                "prune seed {seed} E {e:.4} its {its} {:.1}s",
                t.elapsed().as_secs_f64()
            );
            if std::env::var("MATCH").is_ok() {
                matchup(anim, &cur, bones);
            }
        }
        return;
    }
    let mut es = vec![];
    for &seed in &seeds {
        let opts = FitOptions {
            bones,
            seed,
            ..FitOptions::default()
        };
        let t = std::time::Instant::now();
        let r = fit(anim, &opts, None, &|_| {}).unwrap();
        let e = 2.0 * metrics::measure_fit(anim, &r.skinning).metrics.erms_diag;
        println!(
            "seed {seed} E {e:.4} iters {} {:.2}s {:?}",
            r.history.len(),
            t.elapsed().as_secs_f64(),
            r.stops
        );
        es.push(e);
        if let Ok(it) = std::env::var("LBFGS") {
            let o = FitOptions {
                lbfgs: LbfgsOptions {
                    max_iterations: it.parse().unwrap(),
                    ..LbfgsOptions::default()
                },
                ..opts.clone()
            };
            let t = std::time::Instant::now();
            let (s2, stop) = lbfgs::solve(anim, r.skinning.clone(), &o, &mut |_| {}).unwrap();
            println!(
                "  + lbfgs E {:.4} {:?} {:.1}s",
                2.0 * metrics::measure_fit(anim, &s2).metrics.erms_diag,
                stop,
                t.elapsed().as_secs_f64()
            );
        }
        if std::env::var("MATCH").is_ok() {
            matchup(anim, &r.skinning, bones);
        }
    }
    es.sort_by(f64::total_cmp);
    println!("median {:.4} max {:.4}", es[es.len() / 2], es[es.len() - 1]);
}

fn truth(anim: &Animation, bones: usize) -> Vec<BoneTransform> {
    let raw = std::fs::read("/tmp/tree_T.bin").unwrap();
    let f: Vec<f64> = raw
        .chunks(8)
        .map(|c| f64::from_le_bytes(c.try_into().unwrap()))
        .collect();
    let mut tf = vec![];
    for p in 0..anim.num_frames() {
        for b in 0..bones {
            let o = (p * bones + b) * 12;
            let m = nalgebra::Matrix3::new(
                f[o],
                f[o + 1],
                f[o + 2],
                f[o + 4],
                f[o + 5],
                f[o + 6],
                f[o + 8],
                f[o + 9],
                f[o + 10],
            );
            let t = nalgebra::Vector3::new(f[o + 3], f[o + 7], f[o + 11]);
            tf.push(BoneTransform::new(m, t));
        }
    }
    tf
}
fn matchup(anim: &Animation, s: &Skinning, bones: usize) {
    let tt = truth(anim, bones);
    let diag = anim.rest_diagonal();
    let nb = s.num_bones;
    let pc = anim.num_frames();
    // per fitted bone: its weighted vertex centroid
    let mut line = String::new();
    let mut used = vec![0; bones];
    for c in 0..nb {
        let mut cen = nalgebra::Vector3::zeros();
        let mut ws = 0.0;
        for i in 0..anim.num_vertices() {
            for (b, w) in s.weights.vertex(i) {
                if b == c {
                    cen += w * anim.rest[i];
                    ws += w;
                }
            }
        }
        cen /= ws.max(1e-12);
        let mut best = (f64::INFINITY, 0);
        for b in 0..bones {
            let d: f64 = (0..pc)
                .map(|p| {
                    (s.transforms[p * nb + c].apply(&cen) - tt[p * bones + b].apply(&cen))
                        .norm_squared()
                })
                .sum::<f64>();
            let d = (d / pc as f64).sqrt() / diag * 1000.0;
            if d < best.0 {
                best = (d, b);
            }
        }
        used[best.1] += 1;
        line += &format!(" {c}->{}({:.1},w{:.0})", best.1, best.0, ws);
    }
    println!("{line}");
    println!("true bones matched count: {:?}", used);
}

fn drop_bone(s: &Skinning, b: usize) -> Skinning {
    let nb = s.num_bones;
    let pc = s.num_frames();
    let mut tf = vec![];
    for p in 0..pc {
        for c in 0..nb {
            if c != b {
                tf.push(s.transforms[p * nb + c]);
            }
        }
    }
    let n = s.weights.num_vertices();
    let k = 4;
    let mut w = Weights::zeros(n, k);
    for i in 0..n {
        let mut pairs: Vec<(usize, f64)> = s
            .weights
            .vertex(i)
            .filter(|x| x.0 != b && x.1 > 0.0)
            .map(|(c, x)| (if c > b { c - 1 } else { c }, x))
            .collect();
        let sum: f64 = pairs.iter().map(|x| x.1).sum();
        if sum > 0.0 {
            pairs.iter_mut().for_each(|x| x.1 /= sum);
        } else {
            pairs = vec![(0, 1.0)];
        }
        w.set_vertex(i, &pairs);
    }
    Skinning {
        num_bones: nb - 1,
        transforms: tf,
        weights: w,
    }
}
