//! The same grid as a Slurm job array (`reg sweep --slurm`).

use super::spec::{Spec, SweepRun};
use std::path::Path;

/// `arg` quoted for a POSIX shell where needed.
pub fn shell_quote(arg: &str) -> String {
    let plain = !arg.is_empty()
        && arg
            .chars()
            .all(|c| c.is_ascii_alphanumeric() || "-_./=:,+@%".contains(c));
    if plain {
        arg.to_string()
    } else {
        format!("'{}'", arg.replace('\'', r"'\''"))
    }
}

/// A command as one shell line.
pub fn shell_line(command: &[String]) -> String {
    command
        .iter()
        .map(|a| shell_quote(a))
        .collect::<Vec<_>>()
        .join(" ")
}

/// A Slurm job-array script for `runs`: one array index per run, each running the run's
/// `reg train` command with the same skip/resume logic as `reg sweep`.
pub fn slurm_script(spec: &Spec, runs: &[SweepRun], program: &Path) -> String {
    let spec_arg = shell_quote(&spec.path.to_string_lossy());
    let job = spec
        .path
        .file_stem()
        .map_or("sweep".into(), |s| s.to_string_lossy().into_owned());
    let mut s = format!(
        r#"#!/bin/bash
# Slurm job array for the reg sweep {spec_arg}: {n} runs, one per array index, written by
# `reg sweep {spec_arg} --slurm FILE`. Each index runs one `reg train` command with the
# logic of `reg sweep`: a run with summary.json or final.safetensors is left alone, one
# with a checkpoint continues with --resume, anything else starts fresh. Its output goes to
# RUN_DIR/train.log. Relative paths are relative to the submission directory.
#
# Submit from the directory `reg sweep` would run in:
#     sbatch FILE
# When every index has finished (or as a dependent job,
# `sbatch --dependency=afterany:JOBID --wrap "reg sweep {spec_arg} --report"`):
#     reg sweep {spec_arg} --report
# writes the runs' summary.json, {out}/summary.md and {out}/summary.json.
#SBATCH --job-name=reg-{job}
#SBATCH --array={array}
#SBATCH --cpus-per-task=4
#SBATCH --output=slurm-%A_%a.out
set -euo pipefail
export RAYON_NUM_THREADS="${{SLURM_CPUS_PER_TASK:-1}}"
case "${{SLURM_ARRAY_TASK_ID:?not set: submit this script with sbatch}}" in
"#,
        n = runs.len(),
        out = shell_quote(&spec.out.to_string_lossy()),
        array = array_spec(runs),
    );
    for run in runs {
        s.push_str(&format!(
            "{}) RUN_DIR={}\n    CMD=({}) ;;\n",
            run.index,
            shell_quote(&run.dir.to_string_lossy()),
            shell_line(&run.command(program))
        ));
    }
    s.push_str(
        r##"*) echo "no run with array index $SLURM_ARRAY_TASK_ID" >&2; exit 2 ;;
esac
# The reg binary that wrote this script, unless REG names another one
# (`sbatch --export=ALL,REG=/path/to/reg FILE`).
CMD[0]="${REG:-${CMD[0]}}"
if [ -f "$RUN_DIR/summary.json" ] || [ -f "$RUN_DIR/final.safetensors" ]; then
    echo "$RUN_DIR: finished already"
    exit 0
fi
mkdir -p "$RUN_DIR"
if compgen -G "$RUN_DIR/ckpt_*.safetensors" > /dev/null; then
    CMD+=(--resume)
else
    rm -f "$RUN_DIR/log.jsonl" "$RUN_DIR/config.json"
    : > "$RUN_DIR/train.log"
fi
echo "# slurm ${SLURM_ARRAY_JOB_ID:-?}_${SLURM_ARRAY_TASK_ID}: ${CMD[*]}" >> "$RUN_DIR/train.log"
"${CMD[@]}" >> "$RUN_DIR/train.log" 2>&1
"##,
    );
    s
}

/// Slurm's `--array` value for these runs' grid indices: `0-11` for a whole grid, ranges
/// joined by commas (`0-2,6-8`) for a part of one.
fn array_spec(runs: &[SweepRun]) -> String {
    let mut parts: Vec<(usize, usize)> = Vec::new();
    for r in runs {
        match parts.last_mut() {
            Some((_, end)) if *end + 1 == r.index => *end = r.index,
            _ => parts.push((r.index, r.index)),
        }
    }
    parts
        .iter()
        .map(|&(a, b)| {
            if a == b {
                a.to_string()
            } else {
                format!("{a}-{b}")
            }
        })
        .collect::<Vec<_>>()
        .join(",")
}
