//! Prints the docs/simplify.md result tables: each scan of ../shared/data (or $LAYERMESH_DATA)
//! simplified injectively to the paper's target and to 1 % of its triangles, with the
//! simplifier's report and an independent parameterisation check of the scan over the result.
//! With the default options (the fold guard on), and also to 2,000 triangles; with
//! `--no-fold-guard`, without the guard.
//!
//!     cargo run --release --example simplify_table [-- --no-fold-guard]

use std::path::PathBuf;

use layermesh::mesh::io;
use layermesh::param::{CheckOptions, Param, ParamOptions};
use layermesh::simplify::{SimplifyOptions, injective};

fn main() {
    let data = std::env::var_os("LAYERMESH_DATA")
        .map(PathBuf::from)
        .unwrap_or_else(|| PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../shared/data"));
    let guard = !std::env::args().any(|a| a == "--no-fold-guard");
    let mut cases = vec![
        ("horse.ply", 504),
        ("horse.ply", 970),
        ("nefertiti-lowres.obj", 84),
        ("nefertiti-lowres.obj", 700),
        ("bun_zipper.ply", 500),
        ("bun_zipper.ply", 695),
    ];
    if guard {
        // The guard blocks the horse above 970: 2,000 instead.
        cases[1].1 = 2000;
        cases.insert(4, ("nefertiti-lowres.obj", 2000));
    }
    println!(
        "| scan -> target | triangles out | stop | time s (setup / collapse) | Metro fwd mean / max (diag) | Metro bwd mean / max (diag) | Hausdorff (diag) | mapped | violations (scan's own folds) | fold once / none / >1 | rejected: topology, flip, quality, unmappable, eq10, mapped flip, fold |"
    );
    println!("|---|---|---|---|---|---|---|---|---|---|---|");
    for (name, target) in cases {
        let (mesh, _) = io::load(&data.join(name)).expect("scan");
        let o = SimplifyOptions {
            target_triangles: Some(target),
            fold_guard: SimplifyOptions::default().fold_guard.filter(|_| guard),
            ..Default::default()
        };
        let (control, param, r) = injective(&mesh, &o, None).expect("simplify");
        // Independent: a fresh parameterisation of the scan over the result, and its check.
        let fresh = Param::build(
            &control,
            &mesh,
            &ParamOptions { max_abs_d: Some(param.max_abs_d()), ..Default::default() },
            None,
        )
        .expect("param")
        .0;
        assert!(fresh.points() == param.points());
        let check = fresh.check(&mesh, &CheckOptions::default(), None).expect("check");
        let own = Param::build(&mesh, &mesh, &ParamOptions::default(), None).expect("param").0;
        let folds =
            own.check(&mesh, &CheckOptions { fold_samples: 0, ..Default::default() }, None).expect("check");
        let beyond = check.triangles_with(0xff).iter().filter(|&&t| folds.flags[t as usize] == 0).count();
        let m = r.metro.expect("metro");
        let mut referenced = vec![false; mesh.vertex_count()];
        mesh.triangles().iter().flatten().for_each(|&v| referenced[v as usize] = true);
        let mapped = (0..mesh.vertex_count())
            .filter(|&i| referenced[i] && fresh.points()[i].status == layermesh::param::PointStatus::Mapped)
            .count();
        let referenced = referenced.iter().filter(|&&r| r).count();
        let rj = r.rejected;
        println!(
            "| {name} -> {target} | {} | {:?} | {:.2} ({:.2} / {:.2}) | {:.2e} / {:.2e} | {:.2e} / {:.2e} | {:.2e} | {} of {} referenced | {} ({} beyond them) | {:.5} / {:.5} / {:.5} | {}, {}, {}, {}, {}, {}, {} |",
            r.triangles,
            r.stop,
            r.seconds.setup + r.seconds.collapse,
            r.seconds.setup,
            r.seconds.collapse,
            m.forward.mean / m.diagonal,
            m.forward.max / m.diagonal,
            m.backward.mean / m.diagonal,
            m.backward.max / m.diagonal,
            m.hausdorff / m.diagonal,
            mapped,
            referenced,
            check.violations,
            beyond,
            check.fold.exactly_once_fraction(),
            check.fold.none_fraction(),
            check.fold.multiple_fraction(),
            rj.topology,
            rj.flip,
            rj.quality,
            rj.unmappable,
            rj.eq10,
            rj.mapped_flip,
            rj.fold,
        );
    }
}
