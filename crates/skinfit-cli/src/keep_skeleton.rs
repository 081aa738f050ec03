//! `compress --keep-skeleton`: a skinned character's animated morph targets become a few
//! joints added to its own rig ([`skinfit_core::extra_joints`]); everything else of the file
//! stays ([`crate::io::gltf::keep`]).

use crate::error::{Error, Result};
use crate::io::gltf::keep::{self, KeptGroup};
use crate::io::gltf::pack::{array, index};
use crate::io::gltf::scene::Hierarchy;
use crate::io::gltf::write::Format;
use crate::io::source::{AnimatedGroup, SkeletonParent, Source};
use crate::io::{self, ReadOptions};
use crate::output::PendingFile;
use crate::pipeline::{self, CompressOptions, Compressed, Observer};
use crate::report::{Bandwidth, Bytes, GroupReport, KeptSkeletonReport, Report};
use nalgebra::Matrix4;
use skinfit_core::extra_joints::{self, ExtraJoints, ExtraOptions};
use skinfit_core::metrics::{ErrorAccumulator, ErrorReport};
use skinfit_core::{BoneModel, BoneTransform, Init, Skinning};
use std::path::{Path, PathBuf};
use std::time::Instant;

/// The options `--keep-skeleton` cannot go with, as a usage error.
fn check_options(opts: &CompressOptions) -> Result<()> {
    let refuse = |m: &str| Err(Error::Usage(format!("--keep-skeleton {m}")));
    if matches!(opts.fit.init, Init::GivenBones | Init::GivenWeights) {
        return refuse(&format!(
            "keeps the input's joints and weights itself: drop --init {}",
            opts.fit.init.name()
        ));
    }
    if opts.skeleton.is_some() {
        return refuse("keeps the input's rig: drop --skeleton");
    }
    if opts.fit.bone_model == BoneModel::Affine {
        return refuse("adds rigid joints: drop --bone-model affine");
    }
    if opts.read.merge {
        return refuse("keeps each mesh's own skin: drop --merge");
    }
    Ok(())
}

/// Whether a `weights` channel of the clips read drives `node`'s morph targets.
fn morphs_animated(src: &Source, node: usize) -> bool {
    let anims = array(src.doc.json(), "animations");
    src.clips.iter().filter_map(|c| c.animation).any(|a| {
        anims.get(a).is_some_and(|a| {
            array(a, "channels").iter().any(|ch| {
                index(ch.pointer("/target/node")) == Some(node)
                    && ch.pointer("/target/path").and_then(|p| p.as_str()) == Some("weights")
            })
        })
    })
}

/// The locked rig a group's joints are fitted on.
struct Locked {
    /// The locked joints' skinning matrices (rest → frame p) and the input's weights.
    skinning: Skinning,
    /// Their bind frames F_j.
    bind: Vec<BoneTransform>,
    /// The vertices whose weights are solved again.
    moved: Vec<bool>,
}

/// The groups to convert, with their locked rigs: skinned meshes with animated morph targets
/// that move some vertex (none of them without skin weights), and morph meshes on a node
/// below a skin's joint (the node their one locked joint, fitted in its space). Errors when
/// there is none, or for a morph on a weightless vertex.
fn groups_to_convert(file: &Path, src: &Source) -> Result<Vec<(usize, Locked)>> {
    let root = src.doc.root();
    let hierarchy = Hierarchy::new(root, file)?;
    let joints: Vec<usize> = root
        .skins
        .iter()
        .flat_map(|s| s.joints.iter().copied())
        .collect();
    let mut found = Vec::new();
    let mut rigged = false;
    for (g, group) in src.groups.iter().enumerate() {
        let node = group.parts[0].node;
        let below_joint = matches!(group.parent, SkeletonParent::Node(_))
            && joints
                .iter()
                .any(|&j| j != node && hierarchy.is_under(node, j));
        rigged |= group.rig.is_some() || below_joint;
        if !morphs_animated(src, node) {
            continue;
        }
        let locked = match &group.rig {
            Some(rig) => {
                let d = &rig.detail;
                if let Some(i) = (0..d.morphed.len()).find(|&i| d.morphed[i] && d.weightless[i]) {
                    return Err(Error::input(
                        file,
                        format!(
                            "{}: vertex {i} is moved by a morph target but has no skin weights \
                             (all zero); --keep-skeleton needs every morphed vertex skinned",
                            group.name
                        ),
                    ));
                }
                Locked {
                    skinning: rig.skinning.clone(),
                    bind: bind_frames(file, group)?,
                    moved: d.morphed.clone(),
                }
            }
            None if below_joint => {
                let a = &group.animation;
                let n = a.num_vertices();
                Locked {
                    skinning: Skinning {
                        num_bones: 1,
                        transforms: vec![BoneTransform::IDENTITY; a.num_frames()],
                        weights: skinfit_core::Weights::one_hot(&vec![0; n], 1),
                    },
                    bind: vec![BoneTransform::IDENTITY],
                    moved: (0..n)
                        .map(|i| (0..a.num_frames()).any(|p| a.position(p, i) != a.rest[i]))
                        .collect(),
                }
            }
            None => continue,
        };
        if locked.moved.iter().any(|&m| m) {
            found.push((g, locked));
        }
    }
    if !rigged {
        return Err(Error::input(
            file,
            "--keep-skeleton needs a skinned mesh; this input has no skin",
        ));
    }
    if found.is_empty() {
        return Err(Error::input(
            file,
            "--keep-skeleton needs animated morph targets on a skinned mesh (or on a mesh \
             below a joint); no clip read animates the morph weights of one",
        ));
    }
    Ok(found)
}

/// The bind frames F_j as affine maps: rest pose → joint j's frame at bind, IBM_j·M⁻¹ (M the
/// rest map, see [`crate::io::source::SkinDetail`]).
fn bind_frames(file: &Path, group: &AnimatedGroup) -> Result<Vec<BoneTransform>> {
    let rig = group.rig.as_ref().expect("a converted group has a rig");
    let from_rest = match rig.detail.rest_map {
        Some(m) => m.try_inverse().ok_or_else(|| {
            Error::input(
                file,
                format!("{}: its rest skinning matrix is singular", group.name),
            )
        })?,
        None => Matrix4::identity(),
    };
    rig.detail
        .inverse_bind
        .iter()
        .map(|ibm| ibm * from_rest)
        .enumerate()
        .map(|(j, m)| {
            let affine = m
                .row(3)
                .iter()
                .zip([0.0, 0.0, 0.0, 1.0])
                .all(|(a, b)| (a - b).abs() <= 1e-9 * m.amax().max(1.0));
            if !affine {
                return Err(Error::input(
                    file,
                    format!("{}: inverse bind matrix {j} is not affine", group.name),
                ));
            }
            Ok(BoneTransform::new(
                m.fixed_view::<3, 3>(0, 0).into_owned(),
                m.fixed_view::<3, 1>(0, 3).into_owned(),
            ))
        })
        .collect()
}

/// The error (world space, against `diag`) of showing each group deformed by `model(g)`
/// (None: as the input plays it). One deformation buffer serves every group and frame.
fn world_error<'a>(
    src: &Source,
    diag: f64,
    model: &dyn Fn(usize) -> Option<&'a Skinning>,
) -> ErrorReport {
    let mut acc = ErrorAccumulator::new(src.num_vertices(), diag);
    let (mut fit, mut shown) = (Vec::new(), Vec::with_capacity(src.num_vertices()));
    for p in 0..src.num_frames() {
        shown.clear();
        for (g, group) in src.groups.iter().enumerate() {
            match model(g) {
                Some(s) => {
                    group.deform(s, p, &mut fit);
                    shown.extend(group.world_points(p, &fit));
                }
                None => shown.extend(group.world_frame(p)),
            }
        }
        acc.add_frame(&src.world_frame(p), &shown);
    }
    acc.finish()
}

/// The error (its fit space, against `diag`) of `group` deformed by `s`, the positions as
/// f32; the buffers made once for all frames.
fn group_error(group: &AnimatedGroup, s: &Skinning, diag: f64) -> ErrorReport {
    let mut acc = ErrorAccumulator::new(group.animation.num_vertices(), diag);
    let (mut fit, mut shown) = (Vec::new(), Vec::new());
    for p in 0..group.animation.num_frames() {
        group.deform(s, p, &mut fit);
        shown.clear();
        shown.extend(fit.iter().map(|v| [v.x as f32, v.y as f32, v.z as f32]));
        acc.add_frame(group.animation.frame(p), &shown);
    }
    acc.finish()
}

/// The fit of `n` joints onto group `g`.
fn fit_group(
    file: &Path,
    group: &AnimatedGroup,
    locked: &Locked,
    n: usize,
    k: usize,
) -> Result<ExtraJoints> {
    let opts = ExtraOptions {
        bones: n,
        max_influences: k,
        ..ExtraOptions::default()
    };
    extra_joints::fit(
        &group.animation,
        &locked.skinning,
        &locked.bind,
        &locked.moved,
        &opts,
    )
    .map_err(|e| match e {
        skinfit_core::Error::InvalidOption { .. } => Error::Fit(e),
        other => Error::input(file, format!("{}: {other}", group.name)),
    })
}

/// The fewest joints (doubling, then halving the gap) whose model of `group` meets the
/// search's target, at most `max_bones` or the moved vertices.
fn search_group(
    file: &Path,
    group: &AnimatedGroup,
    locked: &Locked,
    opts: &CompressOptions,
    search: &pipeline::BoneSearch,
    world_diag: f64,
) -> Result<ExtraJoints> {
    let target = pipeline::group_target(&search.target, world_diag, group);
    let moved = locked.moved.iter().filter(|&&m| m).count();
    let most = search.max_bones.min(moved).max(1);
    let k = opts.fit.max_influences;
    let meets =
        |fit: &ExtraJoints| target.met_by(&group_error(group, &fit.skinning, world_diag).metrics);
    let (mut lo, mut hi) = (0, 1);
    let mut best = fit_group(file, group, locked, 1, k)?;
    while !meets(&best) && hi < most {
        lo = hi;
        hi = (2 * hi).min(most);
        best = fit_group(file, group, locked, hi, k)?;
    }
    while hi - lo > 1 && meets(&best) {
        let mid = (lo + hi) / 2;
        let fit = fit_group(file, group, locked, mid, k)?;
        if meets(&fit) {
            hi = mid;
            best = fit;
        } else {
            lo = mid;
            best = fit_group(file, group, locked, hi, k)?;
        }
    }
    Ok(best)
}

/// The `--keep-skeleton` job (see [`pipeline::compress`], which calls it).
pub(crate) fn compress(
    inputs: &[PathBuf],
    output: &Path,
    format: Format,
    opts: &CompressOptions,
    observer: &dyn Observer,
    started: Instant,
) -> Result<Compressed> {
    check_options(opts)?;
    let first = &inputs[0];
    observer.phase(&format!("reading {}", first.display()));
    let src = io::read_source(inputs, &opts.read)?;
    let to_convert = groups_to_convert(first, &src)?;
    for (g, _) in &to_convert {
        keep::target_of(&src, &src.groups[*g])?;
    }
    let world_diag = pipeline::world_rest_diagonal(&src);
    let mut fits = Vec::with_capacity(to_convert.len());
    for (g, locked) in &to_convert {
        let group = &src.groups[*g];
        observer.phase(&format!("fitting joints to the morphs of {}", group.name));
        let (n, k) = (opts.fit.bones, opts.fit.max_influences);
        fits.push(match &opts.search {
            None => fit_group(first, group, locked, n, k)?,
            Some(search) => search_group(first, group, locked, opts, search, world_diag)?,
        });
    }
    let converted: Vec<usize> = to_convert.iter().map(|(g, _)| *g).collect();
    let kept: Vec<KeptGroup> = converted
        .iter()
        .zip(&fits)
        .map(|(&group, fit)| KeptGroup { group, fit })
        .collect();
    let model_of = |g: usize| converted.iter().position(|&c| c == g).map(|k| &fits[k]);
    let fit_error = world_error(&src, world_diag, &|g| model_of(g).map(|f| &f.skinning));
    let dropped = world_error(&src, world_diag, &|g| {
        let k = converted.iter().position(|&c| c == g)?;
        Some(&to_convert[k].1.skinning)
    });

    let bytes = keep::write_kept(&src, &kept, format)?;
    observer.phase("measuring the written file");
    let read_opts = ReadOptions {
        fps: opts.read.fps,
        ..ReadOptions::default()
    };
    let error_detail =
        pipeline::measure_written(output, &bytes, &read_opts, &src, world_diag, true)?;
    observer.phase(&format!("writing {}", output.display()));
    PendingFile::write(output, &bytes)?.commit(opts.force)?;

    // a morph mesh's node counts as the one joint it keeps
    let kept_joints: usize = to_convert.iter().map(|(_, l)| l.skinning.num_bones).sum();
    let added_joints: usize = fits.iter().map(|f| f.parents.len()).sum();
    let groups: Vec<GroupReport> = kept
        .iter()
        .map(|k| {
            let g = &src.groups[k.group];
            let error = group_error(g, &k.fit.skinning, g.animation.rest_diagonal());
            GroupReport {
                name: g.name.clone(),
                vertices: g.animation.num_vertices(),
                bones: k.fit.skinning.num_bones,
                fit_error: error.metrics.into(),
                stopped: Vec::new(),
                history: Vec::new(),
                skeleton: None,
            }
        })
        .collect();
    let search = opts.search.as_ref().map(|s| crate::report::SearchReport {
        target: s.described.clone(),
        rms_bound: s.target.rms.map(|b| b.resolve(world_diag)),
        max_distance_bound: s.target.max_distance.map(|b| b.resolve(world_diag)),
        max_bones: s.max_bones,
        met: s.target.met_by(&error_detail.metrics),
        skeletons: Vec::new(),
    });
    let mesh = pipeline::rest_mesh(
        &src,
        &src.groups
            .iter()
            .enumerate()
            .map(|(g, group)| match model_of(g) {
                Some(f) => f.skinning.clone(),
                None => group
                    .rig
                    .as_ref()
                    .map_or_else(|| one_bone(group), |r| r.skinning.clone()),
            })
            .collect::<Vec<_>>(),
        &error_detail,
    );
    let bones = kept_joints + added_joints;
    let report = Report {
        status: "ok",
        input: first.display().to_string(),
        output: output.display().to_string(),
        vertices: src.num_vertices(),
        frames: src.num_frames(),
        bones,
        max_influences: fits
            .iter()
            .map(|f| f.skinning.weights.max_influences)
            .max()
            .unwrap_or(opts.fit.max_influences),
        method: "extra-joints".into(),
        init: "morph clusters".into(),
        bone_model: "rigid".into(),
        iterations: fits.iter().map(|f| f.history.len()).sum(),
        seconds: started.elapsed().as_secs_f64(),
        error: error_detail.metrics.into(),
        fit_error: fit_error.metrics.into(),
        bandwidth: Bandwidth::new(src.num_vertices(), bones),
        bytes: Bytes {
            input: io::input_bytes(inputs, &opts.read, &src),
            output: bytes.len() as u64,
        },
        seed: opts.fit.seed,
        options: crate::report::options_of(&opts.fit),
        threads: rayon::current_num_threads(),
        groups,
        history: Vec::new(),
        warnings: crate::io::gltf::read::scene_notes(&src),
        search,
        keep_skeleton: Some(KeptSkeletonReport {
            kept_joints,
            added_joints,
            dropped_morphs_error: dropped.metrics.into(),
        }),
    };
    Ok(Compressed {
        report,
        error_detail,
        mesh,
    })
}

/// A one-bone stand-in model (for the picture's dominant bone) of a group without a skin.
fn one_bone(group: &AnimatedGroup) -> Skinning {
    let n = group.animation.num_vertices();
    Skinning {
        num_bones: 1,
        transforms: vec![BoneTransform::IDENTITY; group.animation.num_frames()],
        weights: skinfit_core::Weights::one_hot(&vec![0; n], 1),
    }
}
