//! The checkpoint file: every part's checksum is verified on load, a damaged byte anywhere
//! is an error naming the file and the part, counters that disagree are refused, and the
//! previous formats (version 3: six parts, the env statistics in the metadata's JSON;
//! version 2: no checksums) still load.

use gbac_ppo::{Checkpoint, CheckpointMeta, PpoError, TrainConfig};

fn meta() -> CheckpointMeta {
    let config = TrainConfig {
        num_envs: 2,
        num_steps: 8,
        ..TrainConfig::atari()
    };
    CheckpointMeta {
        update: 157,
        global_step: 157 * 16,
        episodes: 3,
        recent_returns: vec![1.0, -2.0, 0.5],
        recent_lengths: vec![10, 12, 9],
        best_avg_return: Some(0.25),
        elapsed_s: 12.5,
        config,
        obs_norm: None,
        env_statistics: Some(vec![4, 5, 6]),
    }
}

fn checkpoint() -> Checkpoint {
    Checkpoint {
        meta: meta(),
        model: (0..200u8).collect(),
        optim_main: vec![7; 50],
        optim_location: vec![9; 40],
        env_state: vec![1, 2, 3],
        rollout_state: b"{}".to_vec(),
    }
}

fn message(e: PpoError) -> String {
    e.to_string()
}

/// Offsets of each part's bytes in a version-4 file: `(start, len)`.
fn part_spans(bytes: &[u8]) -> Vec<(usize, usize)> {
    assert_eq!(&bytes[8..12], 4u32.to_le_bytes());
    let mut at = 12;
    let mut spans = Vec::new();
    for _ in 0..7 {
        let len = u64::from_le_bytes(bytes[at..at + 8].try_into().unwrap()) as usize;
        spans.push((at + 8, len));
        at += 8 + len + 4;
    }
    assert_eq!(at, bytes.len(), "seven parts and nothing after them");
    spans
}

#[test]
fn a_checkpoint_round_trips() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("latest.ckpt");
    checkpoint().save(&path).unwrap();
    let back = Checkpoint::load(&path).unwrap();
    let c = checkpoint();
    assert_eq!(back.meta, c.meta);
    assert_eq!(
        (
            back.model,
            back.optim_main,
            back.optim_location,
            back.env_state,
            back.rollout_state
        ),
        (
            c.model,
            c.optim_main,
            c.optim_location,
            c.env_state,
            c.rollout_state
        )
    );
    assert_eq!(Checkpoint::load_meta(&path).unwrap(), meta());
}

/// One flipped byte in any part, the counters' digits included, is refused on load with the
/// file and the part named; nothing loads silently.
#[test]
fn a_flipped_byte_in_any_part_is_named_on_load() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("latest.ckpt");
    checkpoint().save(&path).unwrap();
    let good = std::fs::read(&path).unwrap();
    let names = [
        "metadata",
        "model weights",
        "main optimiser state",
        "location optimiser state",
        "environment state",
        "rollout state",
        "environment statistics",
    ];
    for ((start, len), name) in part_spans(&good).into_iter().zip(names) {
        for at in [start, start + len / 2, start + len - 1] {
            let mut bad = good.clone();
            bad[at] ^= 0x10;
            std::fs::write(&path, &bad).unwrap();
            let e = message(Checkpoint::load(&path).err().expect("a damaged part loads"));
            assert!(
                e.contains(&format!("its {name} is damaged")) && e.contains("latest.ckpt"),
                "byte {at} of the {name}: {e}"
            );
        }
    }
}

/// The case: a digit of the update counter changed (157 -> 187) with the length
/// kept, so the JSON still parses; the checksum catches it, in `load` and `load_meta`.
#[test]
fn a_changed_counter_digit_is_caught() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("latest.ckpt");
    checkpoint().save(&path).unwrap();
    let mut bytes = std::fs::read(&path).unwrap();
    let (start, len) = part_spans(&bytes)[0];
    let json = std::str::from_utf8(&bytes[start..start + len]).unwrap();
    let at = start + json.find("\"update\":157").unwrap() + "\"update\":1".len();
    bytes[at] = b'8';
    std::fs::write(&path, &bytes).unwrap();
    for e in [
        message(Checkpoint::load(&path).err().unwrap()),
        message(Checkpoint::load_meta(&path).err().unwrap()),
    ] {
        assert!(e.contains("its metadata is damaged"), "{e}");
    }
}

#[test]
fn a_truncated_file_says_where_it_ends() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("latest.ckpt");
    checkpoint().save(&path).unwrap();
    let bytes = std::fs::read(&path).unwrap();
    let (start, _) = part_spans(&bytes)[1];
    std::fs::write(&path, &bytes[..start + 10]).unwrap();
    let e = message(Checkpoint::load(&path).err().unwrap());
    assert!(e.contains("truncated in its model weights"), "{e}");
}

/// Counters that disagree with each other are refused even where the checksums hold (a
/// checkpoint written by a buggy or foreign writer).
#[test]
fn counters_that_disagree_are_refused() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("latest.ckpt");
    let mut c = checkpoint();
    c.meta.global_step = 200_000;
    c.save(&path).unwrap();
    let e = message(Checkpoint::load(&path).err().unwrap());
    assert!(
        e.contains("157 updates of 16 steps are not the recorded 200000 steps"),
        "{e}"
    );
    let mut c = checkpoint();
    c.meta.recent_lengths.pop();
    c.save(&path).unwrap();
    let e = message(Checkpoint::load_meta(&path).err().unwrap());
    assert!(e.contains("3 recent returns but 2 recent lengths"), "{e}");
}

/// The env statistics are a binary part of their own (one byte per byte), not a JSON array
/// inside the metadata.
#[test]
fn env_statistics_are_a_part_of_their_own() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("latest.ckpt");
    checkpoint().save(&path).unwrap();
    let bytes = std::fs::read(&path).unwrap();
    let spans = part_spans(&bytes);
    let (start, len) = spans[0];
    let json = std::str::from_utf8(&bytes[start..start + len]).unwrap();
    assert!(!json.contains("env_statistics"), "{json}");
    let (start, len) = spans[6];
    assert_eq!(&bytes[start..start + len], [4, 5, 6]);
    // None: an empty part.
    let mut c = checkpoint();
    c.meta.env_statistics = None;
    c.save(&path).unwrap();
    assert_eq!(part_spans(&std::fs::read(&path).unwrap())[6].1, 0);
    assert_eq!(Checkpoint::load(&path).unwrap().meta.env_statistics, None);
    assert_eq!(Checkpoint::load_meta(&path).unwrap().env_statistics, None);
}

/// An older file: six parts after `version`, with (3) or without (2) checksums, the env
/// statistics inside the metadata's JSON as an array of bytes.
fn old_file(version: u32) -> Vec<u8> {
    let c = checkpoint();
    let mut meta = serde_json::to_value(&c.meta).unwrap();
    meta["env_statistics"] = serde_json::json!([4, 5, 6]);
    let meta = serde_json::to_vec(&meta).unwrap();
    let mut bytes = b"GBACCKPT".to_vec();
    bytes.extend(version.to_le_bytes());
    for part in [
        &meta,
        &c.model,
        &c.optim_main,
        &c.optim_location,
        &c.env_state,
        &c.rollout_state,
    ] {
        bytes.extend((part.len() as u64).to_le_bytes());
        bytes.extend(part.iter());
        if version >= 3 {
            bytes.extend(crc32fast::hash(part).to_le_bytes());
        }
    }
    bytes
}

/// Files of format versions 2 and 3 still load, their env statistics with them.
#[test]
fn version_2_and_3_files_still_load() {
    let c = checkpoint();
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("old.ckpt");
    for version in [2, 3] {
        std::fs::write(&path, old_file(version)).unwrap();
        let back = Checkpoint::load(&path).unwrap();
        assert_eq!(back.meta, c.meta, "version {version}");
        assert_eq!(back.meta.env_statistics, Some(vec![4, 5, 6]));
        assert_eq!(
            (back.model, back.env_state, back.rollout_state),
            (
                c.model.clone(),
                c.env_state.clone(),
                c.rollout_state.clone()
            )
        );
        assert_eq!(Checkpoint::load_meta(&path).unwrap(), c.meta);
        // Read back, it is written as version 4.
        back_to_disk(&path);
    }
    let mut bytes = old_file(2);
    bytes[8] = 9;
    std::fs::write(&path, &bytes).unwrap();
    let e = message(Checkpoint::load(&path).err().unwrap());
    assert!(e.contains("format version 9"), "{e}");
}

fn back_to_disk(path: &std::path::Path) {
    let back = Checkpoint::load(path).unwrap();
    back.save(path).unwrap();
    part_spans(&std::fs::read(path).unwrap());
    assert_eq!(Checkpoint::load(path).unwrap().meta, back.meta);
}

/// A write that fails part way (here the temp file is a link to `/dev/full`, which refuses
/// every write with "no space left on device", as a full disk does) leaves the previous
/// checkpoint whole, removes the partial file and says which checkpoint is the last good one.
#[cfg(target_os = "linux")]
#[test]
fn a_failed_write_removes_its_temp_file_and_keeps_the_last_good_checkpoint() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("latest.ckpt");
    let tmp = dir.path().join(".latest.ckpt.tmp");
    // No checkpoint yet: the message says so.
    std::os::unix::fs::symlink("/dev/full", &tmp).unwrap();
    let first = message(checkpoint().save(&path).unwrap_err());
    assert!(first.contains("No space left on device"), "{first}");
    assert!(first.contains("no checkpoint exists yet"), "{first}");
    assert!(!tmp.exists() && std::fs::symlink_metadata(&tmp).is_err());
    // A good one, then a failed one: the good one stays and is named.
    checkpoint().save(&path).unwrap();
    let good = std::fs::read(&path).unwrap();
    std::os::unix::fs::symlink("/dev/full", &tmp).unwrap();
    let mut newer = checkpoint();
    newer.meta.update += 1;
    newer.meta.global_step += 16;
    let err = message(newer.save(&path).unwrap_err());
    assert!(
        err.contains("latest.ckpt is unchanged: it is the last good checkpoint"),
        "{err}"
    );
    assert!(
        std::fs::symlink_metadata(&tmp).is_err(),
        "the temp file stayed"
    );
    assert_eq!(std::fs::read(&path).unwrap(), good);
    assert_eq!(Checkpoint::load(&path).unwrap().meta.update, 157);
}
