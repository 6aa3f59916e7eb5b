//! The fuzzer finds what it is meant to find, and a short pass over every target finds
//! nothing (the long pass is `cargo xtask fuzz`).

use std::path::Path;
use std::time::Duration;

#[test]
fn a_planted_panic_is_found_and_its_input_saved() {
    // A parser that panics on the token `nan`, which the text mutations insert.
    let planted = fuzz::Target {
        name: "planted",
        file: "x.txt",
        seeds: vec![b"1 2 3.5\n4 5 6\n".to_vec()],
        read: |p: &Path| {
            let s = std::fs::read_to_string(p).map_err(|e| e.to_string())?;
            if s.contains("nan") {
                panic!("planted bug");
            }
            Err("not a bug".into())
        },
    };
    let d = tempfile::tempdir().unwrap();
    let findings = d.path().join("findings");
    let r = fuzz::run(
        &planted,
        3000,
        1,
        d.path(),
        &findings,
        Duration::from_secs(5),
    )
    .unwrap();
    assert!(!r.findings.is_empty(), "{r:?}");
    let (file, what) = &r.findings[0];
    assert!(what.contains("planted bug"), "{what}");
    assert!(std::fs::read_to_string(file).unwrap().contains("nan"));
    assert_eq!(r.execs, 3000);
    assert_eq!(r.rejected + r.findings.len() as u64, 3000);
}

#[test]
fn a_short_pass_over_every_target_finds_nothing() {
    let ycb = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../../shared/data/ycb/lowpoly");
    // As `tpgp-fuzz` does: foreign HDF5 inputs are read by a child process first, so a
    // libhdf5 crash on a mutated hand model is an error, not the end of this test.
    util::h5::isolate_foreign_reads(env!("CARGO_BIN_EXE_tpgp-h5-probe").into());
    util::h5::limit_probe_time(Duration::from_secs(2));
    let targets = fuzz::targets(Some(&ycb)).unwrap();
    assert_eq!(targets.len(), 19);
    let d = tempfile::tempdir().unwrap();
    for t in &targets {
        // Every seed is a valid file of its kind: the pass starts from real inputs.
        for s in &t.seeds {
            let p = d.path().join(t.file);
            std::fs::write(&p, s).unwrap();
            (t.read)(&p).unwrap_or_else(|e| panic!("{}: a seed is refused: {e}", t.name));
        }
        let r = fuzz::run(
            t,
            400,
            0,
            d.path(),
            &d.path().join("f"),
            Duration::from_secs(5),
        )
        .unwrap();
        assert!(r.findings.is_empty(), "{}: {:?}", t.name, r.findings);
        assert!(r.rejected > 0, "{}: no mutation was refused", t.name);
    }
}
