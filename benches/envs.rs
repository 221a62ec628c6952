//! Steps per second of the native tasks, alone, behind the paper's frame-skip stack, and
//! batched in a `ThreadedVecEnv` on one thread and on all of them.
//!
//! `cargo bench --bench envs` prints criterion's figures and then one table of steps/s.

mod support;

use std::hint::black_box;

use criterion::{Criterion, Throughput};
use gbac::envs::native::{Catch, CatchConfig, Pursuit, PursuitConfig};
use gbac::envs::wrappers::{ClipReward, EpisodeStatistics, MaxAndSkip};
use gbac::envs::{Action, Actions, Env, Parallelism, ThreadedVecEnv, VecEnv};
use support::{cell, rate, ratio, timed};

const NUM_ENVS: usize = 8;

/// Steps `env` once with action `t % 3` (Catch) and resets it when its episode ends.
fn step_catch(env: &mut impl Env, t: &mut usize) {
    *t += 1;
    let done = env.step(Action::Discrete(*t % 3)).unwrap().done();
    if done {
        env.reset(None).unwrap();
    }
}

fn bench_single(c: &mut Criterion) {
    let mut group = c.benchmark_group("envs/single");
    group.throughput(Throughput::Elements(1));

    let mut catch = Catch::new(CatchConfig::default()).unwrap();
    catch.reset(Some(0)).unwrap();
    let mut t = 0;
    group.bench_function("catch 210x160", |b| {
        b.iter_custom(|iters| timed("catch", iters, || step_catch(&mut catch, &mut t)))
    });

    let stack = MaxAndSkip::new(
        EpisodeStatistics::new(Catch::new(CatchConfig::default()).unwrap()),
        4,
    );
    let mut stack = ClipReward::new(stack.unwrap());
    stack.reset(Some(0)).unwrap();
    group.bench_function("catch 210x160, stats + max-and-skip 4 + clip", |b| {
        b.iter_custom(|iters| timed("catch stack", iters, || step_catch(&mut stack, &mut t)))
    });

    let distractors = CatchConfig {
        distractors: 8,
        ..CatchConfig::default()
    };
    let mut busy = Catch::new(distractors).unwrap();
    busy.reset(Some(0)).unwrap();
    group.bench_function("catch 210x160, 8 distractors", |b| {
        b.iter_custom(|iters| timed("catch distractors", iters, || step_catch(&mut busy, &mut t)))
    });

    let mut pursuit = Pursuit::new(PursuitConfig::default()).unwrap();
    pursuit.reset(Some(0)).unwrap();
    group.bench_function("pursuit 210x160", |b| {
        b.iter_custom(|iters| {
            timed("pursuit", iters, || {
                let action = [0.3, -0.7];
                let done = pursuit
                    .step(Action::Continuous(black_box(&action)))
                    .unwrap()
                    .done();
                if done {
                    pursuit.reset(None).unwrap();
                }
            })
        })
    });
    group.finish();
}

/// A Catch game behind the paper's frame-skip stack.
fn catch_stack() -> impl Env {
    let catch = Catch::new(CatchConfig::default()).unwrap();
    ClipReward::new(MaxAndSkip::new(EpisodeStatistics::new(catch), 4).unwrap())
}

const VEC_CASES: [(&str, Parallelism); 3] = [
    ("auto", Parallelism::Auto),
    ("always parallel", Parallelism::Always),
    ("never parallel", Parallelism::Never),
];

fn bench_vec(c: &mut Criterion) {
    let mut group = c.benchmark_group("envs/vec");
    group.throughput(Throughput::Elements(NUM_ENVS as u64));
    for (name, parallelism) in VEC_CASES {
        for stacked in [false, true] {
            let envs: Vec<Box<dyn Env>> = (0..NUM_ENVS)
                .map(|_| -> Box<dyn Env> {
                    if stacked {
                        Box::new(catch_stack())
                    } else {
                        Box::new(Catch::new(CatchConfig::default()).unwrap())
                    }
                })
                .collect();
            let mut envs = ThreadedVecEnv::new(envs)
                .unwrap()
                .with_parallelism(parallelism);
            envs.reset(0).unwrap();
            let mut t = 0usize;
            let key = vec_key(name, stacked);
            group.bench_function(&key, |b| {
                b.iter_custom(|iters| {
                    timed(&key, iters, || {
                        t += 1;
                        let actions =
                            Actions::Discrete((0..NUM_ENVS).map(|i| (t + i) % 3).collect());
                        black_box(envs.step(&actions).unwrap().rewards);
                    })
                })
            });
        }
    }
    group.finish();
}

fn vec_key(name: &str, stacked: bool) -> String {
    let env = if stacked { "catch stack" } else { "catch" };
    format!("{NUM_ENVS} x {env}, {name}")
}

fn print_table() {
    let threads = rayon::current_num_threads();
    println!(
        "\nenv steps/s (median of criterion's samples; an agent step of the stack is 4 frames)"
    );
    println!("| env | steps/s |");
    println!("|---|---:|");
    for (label, key) in [
        ("catch 210x160", "catch"),
        (
            "catch, stats + max-and-skip 4 + clip (agent steps)",
            "catch stack",
        ),
        ("catch, 8 distractors", "catch distractors"),
        ("pursuit 210x160", "pursuit"),
    ] {
        println!("| {label} | {} |", cell(rate(key, 1)));
    }
    println!("\n{NUM_ENVS} envs in a ThreadedVecEnv, env steps/s ({threads} threads)");
    println!("| envs | auto | always parallel | never parallel | always / never |");
    println!("|---|---:|---:|---:|---:|");
    for stacked in [false, true] {
        let [auto, always, never] =
            VEC_CASES.map(|(name, _)| rate(&vec_key(name, stacked), NUM_ENVS));
        let env = if stacked {
            "catch + stack (agent steps)"
        } else {
            "catch"
        };
        println!(
            "| {env} | {} | {} | {} | {} |",
            cell(auto),
            cell(always),
            cell(never),
            ratio(always, never)
        );
    }
}

fn main() {
    let mut criterion = support::criterion();
    bench_single(&mut criterion);
    bench_vec(&mut criterion);
    criterion.final_summary();
    print_table();
}
