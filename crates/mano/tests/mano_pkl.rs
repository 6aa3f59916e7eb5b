//! The HDF5 model file and the MANO pickle converter, checked through independent
//! readers (h5py, numpy's pickle). These need Python with numpy and h5py: `cargo xtask
//! test` provides them and sets TPGP_REQUIRE_PYTHON_CHECKS=1, so they run there; a plain
//! `cargo test` without them prints that they were skipped.

use std::path::{Path, PathBuf};
use std::process::Command;

use mano::{file, open_hand};

/// Serialises these tests: a Python child spawned by one test inherits (and keeps) the
/// descriptor, and so HDF5's file lock, of a file another test thread has open.
static SERIAL: std::sync::Mutex<()> = std::sync::Mutex::new(());

fn serial() -> std::sync::MutexGuard<'static, ()> {
    SERIAL.lock().unwrap_or_else(|e| e.into_inner())
}

fn python() -> Option<String> {
    let py = std::env::var("TPGP_PYTHON").unwrap_or_else(|_| "python3".into());
    let ok = Command::new(&py)
        .args(["-c", "import numpy, h5py"])
        .status()
        .is_ok_and(|s| s.success());
    if ok {
        return Some(py);
    }
    assert!(
        std::env::var("TPGP_REQUIRE_PYTHON_CHECKS").is_err(),
        "TPGP_REQUIRE_PYTHON_CHECKS is set but `{py} -c 'import numpy, h5py'` fails"
    );
    eprintln!("skipped: no Python with numpy and h5py (run through `cargo xtask test`)");
    None
}

fn script() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../scripts/mano_pkl.py")
}

/// The open hand saved as our HDF5 file and exported as a MANO-format pickle in `dir`.
fn exported(py: &str, dir: &Path) -> (PathBuf, PathBuf) {
    let h5 = dir.join("open.h5");
    let pkl = dir.join("open.pkl");
    file::save(open_hand(), &h5).unwrap();
    let (ok, text) = run_py(
        py,
        &[
            script().as_ref(),
            "export".as_ref(),
            h5.as_ref(),
            pkl.as_ref(),
        ],
    );
    assert!(ok, "{text}");
    (h5, pkl)
}

/// `mano_pkl.py import SRC DST`.
fn import(py: &str, src: &Path, dst: &Path) -> (bool, String) {
    run_py(
        py,
        &[
            script().as_ref(),
            "import".as_ref(),
            src.as_ref(),
            dst.as_ref(),
        ],
    )
}

fn run_py(py: &str, args: &[&std::ffi::OsStr]) -> (bool, String) {
    let out = Command::new(py).args(args).output().unwrap();
    let text =
        String::from_utf8_lossy(&out.stdout).into_owned() + &String::from_utf8_lossy(&out.stderr);
    (out.status.success(), text)
}

#[test]
fn model_file_round_trips_and_h5py_reads_the_same_numbers() {
    let _guard = serial();
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("open.h5");
    file::save(open_hand(), &p).unwrap();
    let back = file::load(&p).unwrap();
    assert_eq!(&back, open_hand());

    let Some(py) = python() else { return };
    let code = format!(
        "import h5py, numpy as np\nf = h5py.File({:?}, 'r')\n\
         print(f.attrs['format'], f['v_template'].shape[0], f['faces'].shape[0], \
         repr(float(f['v_template'][:].sum())), repr(float(f['weights'][:, 5].sum())), list(f['tip_ids'][:]))",
        p.display().to_string()
    );
    let (ok, text) = run_py(&py, &["-c".as_ref(), code.as_ref()]);
    assert!(ok, "{text}");
    let h = open_hand();
    let vsum: f64 = h.v_template.iter().flatten().sum();
    let w5: f64 = h.weights.chunks(16).map(|w| w[5]).sum();
    let parts: Vec<&str> = text.split_whitespace().collect();
    assert_eq!(parts[0], "tpgp-hand-model");
    assert_eq!(parts[1].parse::<usize>().unwrap(), h.num_vertices());
    assert_eq!(parts[2].parse::<usize>().unwrap(), h.faces.len());
    assert!((parts[3].parse::<f64>().unwrap() - vsum).abs() < 1e-9);
    assert!((parts[4].parse::<f64>().unwrap() - w5).abs() < 1e-9);
    assert!(
        text.contains(&format!("np.uint32({})", h.tip_ids[0]))
            || text.contains(&format!("[{},", h.tip_ids[0])),
        "{text}"
    );
}

#[test]
fn open_hand_survives_export_to_mano_pickle_and_import_back() {
    let _guard = serial();
    let Some(py) = python() else { return };
    let dir = tempfile::tempdir().unwrap();
    let (_, pkl) = exported(&py, dir.path());
    let back = dir.path().join("back.h5");
    let (ok, text) = import(&py, &pkl, &back);
    assert!(ok, "{text}");
    let m = file::load(&back).unwrap();
    let h = open_hand();
    assert_eq!(m.v_template, h.v_template);
    assert_eq!(m.faces, h.faces);
    assert_eq!(m.weights, h.weights);
    assert_eq!(m.j_regressor, h.j_regressor);
    assert_eq!(m.shapedirs, h.shapedirs);
    assert_eq!(m.tip_ids, h.tip_ids);
}

#[test]
fn chumpy_objects_and_sparse_regressors_are_read_without_chumpy_or_scipy() {
    let _guard = serial();
    let Some(py) = python() else { return };
    let dir = tempfile::tempdir().unwrap();
    let h5 = dir.path().join("open.h5");
    file::save(open_hand(), &h5).unwrap();
    let pkl = dir.path().join("chumpy.pkl");
    let out = dir.path().join("chumpy.h5");
    // Fake `chumpy.ch.Ch` and `scipy.sparse._csc.csc_matrix` classes exist only while
    // the fixture is written, as in MANO_RIGHT.pkl; the converter must not need them.
    let code = format!(
        r#"
import sys, types, pickle, h5py, numpy as np
ch = types.ModuleType('chumpy.ch'); sys.modules['chumpy'] = types.ModuleType('chumpy'); sys.modules['chumpy.ch'] = ch
class Ch:
    def __init__(self, x): self.x = x
Ch.__module__ = 'chumpy.ch'; ch.Ch = Ch
sp = types.ModuleType('scipy.sparse._csc'); sys.modules['scipy.sparse._csc'] = sp
for m in ('scipy', 'scipy.sparse'): sys.modules.setdefault(m, types.ModuleType(m))
class csc_matrix:
    def __init__(self, dense):
        self._shape = dense.shape; data=[]; indices=[]; indptr=[0]
        for c in range(dense.shape[1]):
            nz = np.nonzero(dense[:, c])[0]; indices += list(nz); data += list(dense[nz, c]); indptr.append(len(indices))
        self.data = np.array(data); self.indices = np.array(indices); self.indptr = np.array(indptr)
csc_matrix.__module__ = 'scipy.sparse._csc'; sp.csc_matrix = csc_matrix
f = h5py.File({h5:?}, 'r'); v = f['v_template'][:]; n = v.shape[0]
d = dict(v_template=v, f=f['faces'][:], weights=f['weights'][:], J_regressor=csc_matrix(f['J_regressor'][:]),
         kintree_table=np.array([[4294967295,0,1,2,0,4,5,0,7,8,0,10,11,0,13,14], list(range(16))]),
         shapedirs=Ch(f['shapedirs'][:]), posedirs=np.zeros((n,3,135)), hands_components=np.eye(45),
         hands_mean=np.full(45, 0.1), tip_ids=f['tip_ids'][:])
pickle.dump(d, open({pkl:?}, 'wb'), protocol=2)
"#,
        h5 = h5.display().to_string(),
        pkl = pkl.display().to_string()
    );
    let (ok, text) = run_py(&py, &["-c".as_ref(), code.as_ref()]);
    assert!(ok, "{text}");
    let (ok, text) = import(&py, &pkl, &out);
    assert!(ok, "{text}");
    let m = file::load(&out).unwrap();
    let h = open_hand();
    assert_eq!(m.shapedirs, h.shapedirs);
    assert_eq!(m.j_regressor, h.j_regressor);
    assert_eq!(m.hands_mean, [0.1; 45]);
    assert_eq!(m.hands_components.as_ref().map(Vec::len), Some(45 * 45));
    assert!(m.posedirs.is_none(), "all-zero posedirs are dropped");
}

#[test]
fn malformed_pickles_are_refused_naming_the_key() {
    let _guard = serial();
    let Some(py) = python() else { return };
    let dir = tempfile::tempdir().unwrap();
    let (_, pkl) = exported(&py, dir.path());
    let cases = [
        ("del d['weights']", "`weights` is missing"),
        (
            "d['shapedirs'] = d['shapedirs'][:, :2]",
            "`shapedirs` has shape",
        ),
        (
            "d['v_template'] = d['v_template'][:, :2]",
            "`v_template` has shape",
        ),
        ("d['hands_mean'] = d['hands_mean'] * np.nan", "NaN"),
        // Found by the atheris fuzzer: an out-of-range id crashed the h5py write.
        (
            "d['tip_ids'] = np.array([-864691128455135229, 1, 2, 3, 4])",
            "`tip_ids` refers to vertex -864691128455135229",
        ),
    ];
    for (k, (edit, expect)) in cases.iter().enumerate() {
        let bad = dir.path().join(format!("bad{k}.pkl"));
        let code = format!(
            "import pickle, numpy as np\nd = pickle.load(open({:?}, 'rb'), encoding='latin1')\n{edit}\npickle.dump(d, open({:?}, 'wb'))",
            pkl.display().to_string(),
            bad.display().to_string()
        );
        let (ok, text) = run_py(&py, &["-c".as_ref(), code.as_ref()]);
        assert!(ok, "{text}");
        let out = dir.path().join("never.h5");
        let (ok, text) = import(&py, &bad, &out);
        assert!(!ok, "{edit}: accepted");
        assert!(
            text.contains(expect) && text.contains(&format!("bad{k}.pkl")),
            "{edit}: {text}"
        );
        assert!(!out.exists());
    }
    // Not a pickle at all.
    let junk = dir.path().join("junk.pkl");
    std::fs::write(&junk, b"\x00\x01 not a pickle").unwrap();
    let (ok, text) = import(&py, &junk, &dir.path().join("x.h5"));
    assert!(!ok && text.contains("junk.pkl"), "{text}");

    // Found by the atheris fuzzer: 71 bytes whose LONG_BINPUT names memo slot 175 726 962,
    // which CPython's unpickler grows its memo to (1.4 GB) before failing.
    let memo = dir.path().join("memo.pkl");
    std::fs::write(
        &memo,
        b"\x80\x02\x7d\x71\x00\x28\x58\x0a\x00\x00\x00\x76\x5f\x74\x65\x6d\x70\x6c\x61\x74\
          \x61\x72\x72\x61\x79\x0a\x71\x03\x4b\x00\x85\x71\x04\x63\x5f\x63\x6f\x64\x65\x63\
          \x73\x0a\x01\x00\x00\x00\x00\x00\x00\x00\x05\x58\x01\x00\x00\x00\x62\x71\x06\x58\
          \x06\x00\x00\x00\x00\x00\x00\x00\x00\x00\x00",
    )
    .unwrap();
    assert_eq!(std::fs::metadata(&memo).unwrap().len(), 71);
    let (ok, text) = import(&py, &memo, &dir.path().join("x.h5"));
    assert!(
        !ok && text.contains("memo.pkl") && text.contains("memo index 175726962"),
        "{text}"
    );

    // A pickle that would run a command while loading: refused before anything runs.
    let evil = dir.path().join("evil.pkl");
    let marker = dir.path().join("ran");
    let code = format!(
        "import os, pickle\nclass E:\n    def __reduce__(self): return (os.system, ('touch ' + {:?},))\npickle.dump({{'v_template': E()}}, open({:?}, 'wb'), protocol=2)",
        marker.display().to_string(),
        evil.display().to_string()
    );
    let (ok, text) = run_py(&py, &["-c".as_ref(), code.as_ref()]);
    assert!(ok, "{text}");
    let (ok, text) = import(&py, &evil, &dir.path().join("x.h5"));
    assert!(!ok, "accepted: {text}");
    assert!(
        text.contains("evil.pkl") && text.contains("system") && text.contains("refused"),
        "{text}"
    );
    assert!(!marker.exists(), "the pickle's command ran");
}

#[test]
fn bad_model_files_name_the_dataset() {
    let _guard = serial();
    let dir = tempfile::tempdir().unwrap();
    let missing = dir.path().join("nope.h5");
    assert!(
        file::load(&missing)
            .unwrap_err()
            .to_string()
            .contains("nope.h5")
    );
    let junk = dir.path().join("junk.h5");
    std::fs::write(&junk, b"not hdf5").unwrap();
    let e = file::load(&junk).unwrap_err().to_string();
    assert!(e.contains("junk.h5") && e.contains("HDF5"), "{e}");
    let pkl = dir.path().join("MANO_RIGHT.pkl");
    std::fs::write(&pkl, b"x").unwrap();
    let e = mano::load_model(pkl.to_str().unwrap())
        .unwrap_err()
        .to_string();
    assert!(e.contains("import-mano"), "{e}");
    // Our own model file changed after it was written: its checksum says so.
    let p = dir.path().join("ok.h5");
    file::save(open_hand(), &p).unwrap();
    reshape_weights(&p);
    let e = file::load(&p).unwrap_err().to_string();
    assert!(e.contains("ok.h5") && e.contains("damaged"), "{e}");
    // A model file another program wrote (h5py, through the importer) has no checksum:
    // its wrong-shaped dataset is caught by the read's own checks.
    let Some(py) = python() else { return };
    let (_, pkl) = exported(&py, dir.path());
    let foreign = dir.path().join("foreign.h5");
    let (ok, text) = import(&py, &pkl, &foreign);
    assert!(ok, "{text}");
    assert!(file::load(&foreign).is_ok());
    reshape_weights(&foreign);
    let e = file::load(&foreign).unwrap_err().to_string();
    assert!(e.contains("`weights` has shape [3, 16]"), "{e}");
}

/// Replaces the file's skinning weights by a [3, 16] array, in place.
fn reshape_weights(p: &Path) {
    let f = hdf5::File::open_rw(p).unwrap();
    f.unlink("weights").unwrap();
    f.new_dataset::<f64>()
        .shape([3, 16])
        .create("weights")
        .unwrap();
}

#[test]
fn the_pickle_fuzzers_seeds_are_valid_models_of_their_size() {
    let _guard = serial();
    let Some(py) = python() else { return };
    let dir = tempfile::tempdir().unwrap();
    let harness = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../scripts/fuzz_mano_pkl.py");
    let seeds = dir.path().join("seeds");
    let (ok, text) = run_py(
        &py,
        &[harness.as_ref(), "--write-seeds".as_ref(), seeds.as_ref()],
    );
    assert!(ok, "{text}");
    let mut names: Vec<PathBuf> = std::fs::read_dir(&seeds)
        .unwrap()
        .map(|e| e.unwrap().path())
        .collect();
    names.sort();
    assert_eq!(names.len(), 3);
    for (seed, vertices) in names.iter().zip([8, 8, 5]) {
        let out = seed.with_extension("h5");
        let (ok, text) = import(&py, seed, &out);
        assert!(ok, "{}: {text}", seed.display());
        let m = file::load(&out).unwrap_or_else(|e| panic!("{}: {e}", seed.display()));
        assert_eq!(m.num_vertices(), vertices, "{}", seed.display());
    }
}
