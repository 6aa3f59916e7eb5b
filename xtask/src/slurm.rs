//! `cargo xtask slurm-test`: the sharded evaluation under a real SLURM.
//!
//! Starts a one-node cluster on this machine (munged, slurmctld and slurmd from Debian's
//! slurm-wlm, configured in `target/slurm-test`, loopback only, its own ports), submits
//! `scripts/slurm/submit.sh` — a preparation job that synthesises a small benchmark, an
//! array of 4 `tpgp eval --shard k/4` tasks after it, the merge after them — and checks
//! the merged records and tables against a single-process run of the same evaluation.
//! Then it submits the evaluation again, cancels one shard while it runs (`scancel`),
//! resubmits that shard alone (`submit.sh --resubmit`) and checks again. Every daemon it
//! started is stopped on the way out, passed or failed.

use std::fs;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use crate::deps;

const SHARDS: usize = 4;
/// The cancelled-and-resubmitted shard.
const VICTIM: usize = 2;
const CTLD_PORT: u16 = 16817;
const SLURMD_PORT: u16 = 16818;

/// The daemons; stopped when dropped.
struct Cluster {
    dir: PathBuf,
    conf: PathBuf,
    children: Vec<(String, Child)>,
}

impl Drop for Cluster {
    fn drop(&mut self) {
        for (name, c) in self.children.iter_mut().rev() {
            // SIGTERM first (slurmd then ends its job steps), then make sure.
            let _ = Command::new("kill").arg(c.id().to_string()).status();
            let t = Instant::now();
            while t.elapsed() < Duration::from_secs(10) {
                if let Ok(Some(_)) = c.try_wait() {
                    break;
                }
                std::thread::sleep(Duration::from_millis(100));
            }
            if !matches!(c.try_wait(), Ok(Some(_))) {
                let _ = c.kill();
                let _ = c.wait();
            }
            eprintln!("slurm-test: stopped {name}");
        }
    }
}

fn have(cmd: &str) -> bool {
    Command::new("sh")
        .args(["-c", &format!("command -v {cmd}")])
        .stdout(Stdio::null())
        .status()
        .is_ok_and(|s| s.success())
}

fn output(c: &mut Command) -> Result<String, String> {
    let o = c
        .output()
        .map_err(|e| format!("could not start {:?}: {e}", c.get_program()))?;
    if !o.status.success() {
        return Err(format!(
            "{:?} {:?} failed ({}): {}{}",
            c.get_program(),
            c.get_args().collect::<Vec<_>>(),
            o.status,
            String::from_utf8_lossy(&o.stdout),
            String::from_utf8_lossy(&o.stderr)
        ));
    }
    Ok(String::from_utf8_lossy(&o.stdout).into_owned())
}

fn wait_for(
    what: &str,
    limit: Duration,
    mut ok: impl FnMut() -> Result<bool, String>,
) -> Result<(), String> {
    let t = Instant::now();
    while t.elapsed() < limit {
        if ok()? {
            return Ok(());
        }
        std::thread::sleep(Duration::from_millis(200));
    }
    Err(format!(
        "timed out after {} s waiting for {what}",
        limit.as_secs()
    ))
}

fn short_hostname() -> Result<String, String> {
    Ok(output(Command::new("hostname").arg("-s"))?
        .trim()
        .to_owned())
}

fn mem_mb() -> u64 {
    fs::read_to_string("/proc/meminfo")
        .ok()
        .and_then(|t| {
            t.lines()
                .find_map(|l| l.strip_prefix("MemTotal:"))
                .and_then(|v| v.trim().trim_end_matches("kB").trim().parse::<u64>().ok())
        })
        .map_or(2048, |kb| kb / 1024 * 8 / 10)
}

impl Cluster {
    fn slurm(&self, cmd: &str) -> Command {
        let mut c = Command::new(cmd);
        c.env("SLURM_CONF", &self.conf);
        c
    }

    fn spawn(&mut self, name: &str, mut c: Command) -> Result<(), String> {
        let log = fs::File::create(self.dir.join(format!("{name}.out")))
            .map_err(|e| format!("cannot create {name}.out: {e}"))?;
        let err = log.try_clone().map_err(|e| e.to_string())?;
        let child = c
            .stdout(log)
            .stderr(err)
            .spawn()
            .map_err(|e| format!("could not start {name}: {e}"))?;
        eprintln!("slurm-test: started {name} (pid {})", child.id());
        self.children.push((name.to_owned(), child));
        Ok(())
    }

    fn start(dir: &Path) -> Result<Self, String> {
        let d = |p: &str| dir.join(p);
        for sub in ["state", "spool", "run"] {
            fs::create_dir_all(d(sub)).map_err(|e| format!("cannot create {sub}: {e}"))?;
        }
        let mut cluster = Cluster {
            dir: dir.to_owned(),
            conf: d("slurm.conf"),
            children: Vec::new(),
        };
        // munge: a fresh key, read-only to its owner as munged demands.
        let mut key = vec![0u8; 1024];
        use std::io::Read;
        fs::File::open("/dev/urandom")
            .and_then(|mut f| f.read_exact(&mut key))
            .map_err(|e| format!("cannot read /dev/urandom: {e}"))?;
        let key_path = d("munge.key");
        fs::write(&key_path, &key).map_err(|e| format!("cannot write the munge key: {e}"))?;
        use std::os::unix::fs::PermissionsExt;
        fs::set_permissions(&key_path, fs::Permissions::from_mode(0o400))
            .map_err(|e| format!("cannot chmod the munge key: {e}"))?;
        let socket = d("run/munge.socket");
        let mut m = Command::new("munged");
        m.args(["--force", "--foreground"])
            .arg(format!("--key-file={}", key_path.display()))
            .arg(format!("--socket={}", socket.display()))
            .arg(format!("--pid-file={}", d("run/munged.pid").display()))
            .arg(format!("--log-file={}", d("munged.log").display()))
            .arg(format!("--seed-file={}", d("munged.seed").display()));
        cluster.spawn("munged", m)?;
        wait_for("munged's socket", Duration::from_secs(20), || {
            Ok(socket.exists())
        })?;
        let host = short_hostname()?;
        let cpus = std::thread::available_parallelism().map_or(1, |n| n.get());
        let conf = format!(
            "# Written by `cargo xtask slurm-test`: a one-node cluster on loopback.\n\
             ClusterName=tpgp-test\nSlurmctldHost={host}(127.0.0.1)\n\
             SlurmctldPort={CTLD_PORT}\nSlurmdPort={SLURMD_PORT}\n\
             SlurmUser=root\nSlurmdUser=root\nAuthType=auth/munge\n\
             AuthInfo=socket={sock}\nCredType=cred/munge\n\
             StateSaveLocation={state}\nSlurmdSpoolDir={spool}\n\
             SlurmctldPidFile={run}/slurmctld.pid\nSlurmdPidFile={run}/slurmd.pid\n\
             SlurmctldLogFile={dir}/slurmctld.log\nSlurmdLogFile={dir}/slurmd.log\n\
             ProctrackType=proctrack/linuxproc\nTaskPlugin=task/none\n\
             JobAcctGatherType=jobacct_gather/none\nAccountingStorageType=accounting_storage/none\n\
             SchedulerType=sched/backfill\nSelectType=select/cons_tres\n\
             SelectTypeParameters=CR_Core_Memory\nMpiDefault=none\nSwitchType=switch/none\n\
             ReturnToService=2\nMinJobAge=3600\n\
             NodeName={host} NodeAddr=127.0.0.1 CPUs={cpus} RealMemory={mem} State=UNKNOWN\n\
             PartitionName=test Nodes=ALL Default=YES MaxTime=INFINITE State=UP\n",
            sock = socket.display(),
            state = d("state").display(),
            spool = d("spool").display(),
            run = d("run").display(),
            dir = dir.display(),
            mem = mem_mb(),
        );
        fs::write(&cluster.conf, conf).map_err(|e| format!("cannot write slurm.conf: {e}"))?;
        let mut ctld = cluster.slurm("slurmctld");
        ctld.arg("-D").arg("-i").arg("-f").arg(&cluster.conf);
        cluster.spawn("slurmctld", ctld)?;
        let mut sd = cluster.slurm("slurmd");
        sd.arg("-D").arg("-f").arg(&cluster.conf);
        cluster.spawn("slurmd", sd)?;
        wait_for("the node to be idle", Duration::from_secs(60), || {
            let s = cluster
                .slurm("sinfo")
                .args(["-h", "-N", "-o", "%t"])
                .output();
            Ok(s.is_ok_and(|o| String::from_utf8_lossy(&o.stdout).trim() == "idle"))
        })
        .map_err(|e| format!("{e}; see {}/slurmctld.log and slurmd.log", dir.display()))?;
        Ok(cluster)
    }

    /// `JobState` of every task of a job (one for a plain job or an array task `ID_K`);
    /// empty once forgotten or when scontrol cannot be run.
    fn states(&self, job: &str) -> Vec<String> {
        let Ok(o) = self
            .slurm("scontrol")
            .args(["show", "job", "-o", job])
            .output()
        else {
            return Vec::new();
        };
        String::from_utf8_lossy(&o.stdout)
            .split_whitespace()
            .filter_map(|w| w.strip_prefix("JobState="))
            .map(str::to_owned)
            .collect()
    }

    fn state(&self, job: &str) -> Option<String> {
        self.states(job).into_iter().next()
    }

    /// Waits until every task of `job` has ended; Err unless all COMPLETED.
    fn wait_done(&self, job: &str, limit: Duration, logs: &Path) -> Result<(), String> {
        let mut last = String::new();
        wait_for(&format!("job {job}"), limit, || {
            let states = self.states(job);
            last = states.join(",");
            Ok(!states.is_empty()
                && states.iter().all(|s| {
                    !matches!(
                        s.as_str(),
                        "PENDING" | "RUNNING" | "CONFIGURING" | "COMPLETING"
                    )
                }))
        })
        .map_err(|e| format!("{e} (last state {last})"))?;
        if last.split(',').all(|s| s == "COMPLETED") {
            return Ok(());
        }
        Err(format!(
            "job {job} ended {last}; its logs are in {}",
            logs.display()
        ))
    }
}

/// Records minus what may differ between runs (time, batch size), sorted.
fn records(dir: &Path) -> Result<Vec<serde_json::Value>, String> {
    let path = dir.join("records.jsonl");
    let text = fs::read_to_string(&path).map_err(|e| format!("{}: {e}", path.display()))?;
    let mut v = Vec::new();
    for l in text.lines().filter(|l| !l.trim().is_empty()) {
        let mut r: serde_json::Value =
            serde_json::from_str(l).map_err(|e| format!("{}: {e}", path.display()))?;
        if let Some(o) = r.as_object_mut() {
            o.remove("seconds");
            o.remove("batch");
        }
        v.push(r);
    }
    v.sort_by_key(|r| {
        (
            r["method"].to_string(),
            r["sample"].as_u64(),
            r["seed"].as_u64(),
        )
    });
    Ok(v)
}

/// `tables.md` with Table I's time column and the provenance line left out (they say
/// how long and where, not what).
fn tables(dir: &Path) -> Result<String, String> {
    let path = dir.join("tables.md");
    let text = fs::read_to_string(&path).map_err(|e| format!("{}: {e}", path.display()))?;
    let mut out = Vec::new();
    let mut drop_col: Option<usize> = None;
    for l in text.lines().skip(1) {
        if !l.starts_with('|') {
            drop_col = None;
            out.push(l.to_owned());
            continue;
        }
        let mut cells: Vec<&str> = l.trim_matches('|').split('|').collect();
        if drop_col.is_none() {
            drop_col = cells.iter().position(|c| c.trim().starts_with("Time (s)"));
        }
        if let Some(k) = drop_col.filter(|&k| k < cells.len()) {
            cells.remove(k);
        }
        out.push(cells.join("|"));
    }
    Ok(out.join("\n"))
}

fn same(a: &Path, b: &Path) -> Result<usize, String> {
    let (ra, rb) = (records(a)?, records(b)?);
    if ra != rb {
        let first = ra
            .iter()
            .zip(&rb)
            .position(|(x, y)| x != y)
            .unwrap_or(ra.len().min(rb.len()));
        return Err(format!(
            "{} and {} differ: {} against {} records, first difference at {first}: {} | {}",
            a.display(),
            b.display(),
            ra.len(),
            rb.len(),
            ra.get(first).map_or("-".into(), ToString::to_string),
            rb.get(first).map_or("-".into(), ToString::to_string)
        ));
    }
    if tables(a)? != tables(b)? {
        return Err(format!(
            "the tables of {} and {} differ",
            a.display(),
            b.display()
        ));
    }
    Ok(ra.len())
}

/// The whole records of a `records.jsonl` (a line cut short by a kill left out).
fn whole_lines(p: &Path) -> Vec<String> {
    fs::read_to_string(p).map_or_else(
        |_| Vec::new(),
        |t| {
            t.lines()
                .filter(|l| l.ends_with('}'))
                .map(str::to_owned)
                .collect()
        },
    )
}

pub fn run(env: &deps::Env, root: &Path) -> Result<(), String> {
    let start = Instant::now();
    let missing: Vec<&str> = [
        "munged",
        "slurmctld",
        "slurmd",
        "sbatch",
        "scontrol",
        "scancel",
        "sinfo",
    ]
    .into_iter()
    .filter(|c| !have(c))
    .collect();
    if !missing.is_empty() {
        deps::apt_install(
            true,
            &format!("SLURM ({})", missing.join(", ")),
            &["slurm-wlm", "munge"],
        )?;
    }
    eprintln!("slurm-test: building tpgp (release)");
    let cargo = std::env::var_os("CARGO").unwrap_or_else(|| "cargo".into());
    let mut b = Command::new(cargo);
    b.args(["build", "--release", "-p", "tpgp"]);
    env.apply(&mut b);
    if !b.status().map_err(|e| format!("cargo: {e}"))?.success() {
        return Err("building tpgp failed".into());
    }
    let tpgp = crate::target_dir(root).join("release/tpgp");
    let dir = root.join("target/slurm-test");
    if dir.exists() {
        fs::remove_dir_all(&dir).map_err(|e| format!("cannot clear {}: {e}", dir.display()))?;
    }
    fs::create_dir_all(&dir).map_err(|e| format!("cannot create {}: {e}", dir.display()))?;
    let cluster = Cluster::start(&dir)?;

    // The workload: a small benchmark of two procedural families, planned by the straight
    // line and by TPGP on θp with JTO.
    let p = |x: &str| dir.join(x).display().to_string();
    fs::write(
        dir.join("small.toml"),
        "[synth]\ncandidates_per_object = 12\nantipodal_candidates = 4\nrounds = 1\n\n\
         [planner]\nmax_iters = 30\n\n[jto]\niters = 5\n",
    )
    .map_err(|e| format!("cannot write small.toml: {e}"))?;
    let eval_args = format!(
        "--benchmark {} --config {} --cache {} --split all --methods linear,tpgp-nohposer --renders 0 --gltf 0",
        p("bench.h5"),
        p("small.toml"),
        p("cache")
    );
    let prepare = format!(
        "test -f {b} || {t} data synth --families ball,can --grasps-per-object 3 --config {c} --cache {cache} --out {b}",
        b = p("bench.h5"),
        t = tpgp.display(),
        c = p("small.toml"),
        cache = p("cache"),
    );
    let submit = |out: &str, resubmit: Option<usize>| -> Result<Vec<String>, String> {
        let mut c = cluster.slurm(&root.join("scripts/slurm/submit.sh").display().to_string());
        if let Some(k) = resubmit {
            c.arg("--resubmit").arg(k.to_string());
        }
        c.arg(SHARDS.to_string()).arg(out);
        c.args(eval_args.split_whitespace());
        c.env("TPGP", &tpgp).env("TPGP_PREPARE", &prepare);
        env.apply(&mut c);
        let ids: Vec<String> = output(&mut c)?
            .split_whitespace()
            .map(str::to_owned)
            .collect();
        if ids.len() != 3 {
            return Err(format!("submit.sh printed {ids:?}, not three job ids"));
        }
        eprintln!(
            "slurm-test: submitted prepare {}, array {}, merge {}",
            ids[0], ids[1], ids[2]
        );
        Ok(ids)
    };
    let limit = Duration::from_secs(30 * 60);

    // 1. The array and its merge, against one process.
    let first = p("cluster");
    let ids = submit(&first, None)?;
    let logs = dir.join("cluster/logs");
    cluster.wait_done(&ids[0], limit, &logs)?;
    eprintln!(
        "slurm-test: the preparation job made {}; running the single-process reference",
        p("bench.h5")
    );
    let mut single = Command::new(&tpgp);
    single
        .arg("eval")
        .args(eval_args.split_whitespace())
        .arg("--out")
        .arg(p("single"));
    env.apply(&mut single);
    output(&mut single)?;
    cluster.wait_done(&ids[1], limit, &logs)?;
    cluster.wait_done(&ids[2], limit, &logs)?;
    let n = same(&dir.join("cluster/all"), &dir.join("single"))?;
    eprintln!(
        "slurm-test: the merged run equals the single-process run ({n} records, tables alike)"
    );

    // 2. Again, shard VICTIM cancelled while it runs, then resubmitted alone.
    let second = p("cancel");
    let ids = submit(&second, None)?;
    let logs = dir.join("cancel/logs");
    let victim = format!("{}_{VICTIM}", ids[1]);
    let rec = dir.join(format!("cancel/shard-{VICTIM}/records.jsonl"));
    wait_for(&format!("shard {VICTIM}'s first records"), limit, || {
        Ok(!whole_lines(&rec).is_empty()
            || cluster.state(&victim).is_some_and(|s| s == "COMPLETED"))
    })?;
    output(cluster.slurm("scancel").arg(&victim))?;
    wait_for(
        &format!("shard {VICTIM} to be cancelled"),
        Duration::from_secs(60),
        || {
            Ok(cluster
                .state(&victim)
                .is_some_and(|s| s != "RUNNING" && s != "COMPLETING"))
        },
    )?;
    let how = cluster.state(&victim).unwrap_or_default();
    if how != "CANCELLED" {
        return Err(format!(
            "shard {VICTIM} ended {how} before it could be cancelled mid-run; the workload is too small for this machine"
        ));
    }
    let kept = whole_lines(&rec);
    eprintln!(
        "slurm-test: cancelled shard {VICTIM} mid-run with {} records written",
        kept.len()
    );
    // Its merge can never run now (afterok): cancel it, as a user would.
    let _ = cluster.slurm("scancel").arg(&ids[2]).status();
    for k in (1..=SHARDS).filter(|&k| k != VICTIM) {
        cluster.wait_done(&format!("{}_{k}", ids[1]), limit, &logs)?;
    }
    let again = submit(&second, Some(VICTIM))?;
    cluster.wait_done(&again[1], limit, &logs)?;
    cluster.wait_done(&again[2], limit, &logs)?;
    let now = whole_lines(&rec);
    if !now.starts_with(&kept) {
        return Err(format!(
            "{}: the resubmitted shard rewrote the records it had",
            rec.display()
        ));
    }
    let n = same(&dir.join("cancel/all"), &dir.join("single"))?;
    eprintln!(
        "slurm-test: shard {VICTIM} kept its {} records and the resubmission added {}; the merged run equals the single-process run ({n} records)",
        kept.len(),
        now.len() - kept.len(),
    );
    drop(cluster);
    eprintln!(
        "slurm-test: passed in {:.0} s",
        start.elapsed().as_secs_f64()
    );
    Ok(())
}
