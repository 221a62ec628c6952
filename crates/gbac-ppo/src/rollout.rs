//! Rollout storage: what one rollout of `N` envs x `T` steps records, time-major `[T, N]`.

use gbac_networks::{Act, ActionSpec, Actions, ActionsRef, Frames, RecurrentState, SequenceBatch};

/// One rollout's data. Frames stay `u8` (a 210x160 gray frame is 33.6 kB, not 134 kB of
/// f32), unless observations are normalised (`frames_f32` then holds them).
#[derive(Debug, Clone)]
pub struct Rollout {
    /// Steps `T`.
    pub num_steps: usize,
    /// Envs `N`.
    pub num_envs: usize,
    /// Values per frame.
    pub frame_len: usize,
    /// Frames `[T, N, C, H, W]` (empty when `frames_f32` is used).
    pub frames: Vec<u8>,
    /// Normalised frames `[T, N, C, H, W]`, when the trainer normalises observations.
    pub frames_f32: Vec<f32>,
    /// `[T, N]`: the frame starts a new episode.
    pub starts: Vec<bool>,
    /// Actions taken, `[T, N]` (or `[T, N, dims]`), as sampled (unclipped).
    pub actions: Actions,
    /// Their log-probabilities.
    pub log_probs: Vec<f32>,
    /// Critic values.
    pub values: Vec<f32>,
    /// Rewards (plus `gamma * V(final)` on truncated steps).
    pub rewards: Vec<f32>,
    /// Where each frame was glimpsed (empty without a retina).
    pub glimpse_locations: Vec<[f32; 2]>,
    /// Chosen next locations (empty without a location policy).
    pub locations: Vec<[f32; 2]>,
    /// Their log-probabilities.
    pub location_log_probs: Vec<f32>,
    /// `[N]`: the start flags of the frames after the last step (set by
    /// [`Rollout::finish`]); with `starts` they say which steps are followed by a start
    /// ([`Rollout::next_start`]).
    pub last_starts: Vec<bool>,
    /// The recurrent state before the first step.
    pub initial_state: RecurrentState,
    /// Sequences each env's steps are cut into for minibatches (1: whole envs).
    pub chunks: usize,
    /// The recurrent state before the first step of chunks `1..chunks` (chunk 0's is
    /// `initial_state`).
    pub chunk_states: Vec<RecurrentState>,
    /// GAE advantages.
    pub advantages: Vec<f32>,
    /// GAE returns.
    pub returns: Vec<f32>,
}

/// The rows of a set of envs, gathered time-major, with owned buffers for a [`SequenceBatch`].
#[derive(Debug, Clone)]
pub struct Minibatch {
    /// Sequences in the minibatch, in order (env `e` of chunk `c` is `c * N + e`).
    pub envs: Vec<usize>,
    frames: Vec<u8>,
    frames_f32: Vec<f32>,
    starts: Vec<bool>,
    actions: Actions,
    glimpse_locations: Vec<[f32; 2]>,
    locations: Vec<[f32; 2]>,
    initial_state: RecurrentState,
    /// Old log-probs `[T * B]`.
    pub log_probs: Vec<f32>,
    /// Old location log-probs `[T * B]` (empty without a location policy).
    pub location_log_probs: Vec<f32>,
    /// 1 where the chosen location is glimpsed at the next step, 0 where the next frame
    /// starts an episode (empty without a location policy).
    pub location_mask: Vec<f32>,
    /// Old values.
    pub values: Vec<f32>,
    /// Advantages.
    pub advantages: Vec<f32>,
    /// Returns.
    pub returns: Vec<f32>,
    num_steps: usize,
}

/// Rows of sequences `(first step, env)` of `len` steps each, gathered time-major.
fn gather<T: Copy>(src: &[T], n: usize, per: usize, len: usize, seqs: &[(usize, usize)]) -> Vec<T> {
    if src.is_empty() {
        return Vec::new();
    }
    let mut out = Vec::with_capacity(len * seqs.len() * per);
    for t in 0..len {
        for &(start, e) in seqs {
            let k = ((start + t) * n + e) * per;
            out.extend_from_slice(&src[k..k + per]);
        }
    }
    out
}

impl Rollout {
    /// An empty rollout of `num_envs x num_steps` steps of `frame_len`-value frames, starting
    /// from `initial_state`, its envs' steps cut into `chunks` sequences for minibatches.
    pub fn new(
        num_steps: usize,
        num_envs: usize,
        frame_len: usize,
        actions: ActionSpec,
        initial_state: RecurrentState,
        chunks: usize,
    ) -> Self {
        let samples = num_steps * num_envs;
        Self {
            num_steps,
            num_envs,
            frame_len,
            frames: Vec::new(),
            frames_f32: Vec::new(),
            starts: Vec::with_capacity(samples),
            actions: actions.no_actions(),
            log_probs: Vec::with_capacity(samples),
            values: Vec::with_capacity(samples),
            rewards: Vec::with_capacity(samples),
            glimpse_locations: Vec::new(),
            locations: Vec::new(),
            location_log_probs: Vec::new(),
            last_starts: Vec::new(),
            initial_state,
            chunks,
            chunk_states: Vec::new(),
            advantages: Vec::new(),
            returns: Vec::new(),
        }
    }

    /// Records one step of all envs: the frames as the model read them, their start flags
    /// and what the model chose (rewards are added by the caller once the envs stepped).
    pub fn push(&mut self, frames: Frames<'_>, starts: &[bool], act: &Act) {
        let capacity = self.num_steps * self.num_envs * self.frame_len;
        match frames {
            Frames::U8(f) => {
                self.frames
                    .reserve(capacity.saturating_sub(self.frames.len()));
                self.frames.extend_from_slice(f);
            }
            Frames::F32(f) => {
                self.frames_f32
                    .reserve(capacity.saturating_sub(self.frames_f32.len()));
                self.frames_f32.extend_from_slice(f);
            }
        }
        self.starts.extend_from_slice(starts);
        self.actions.append(&act.actions);
        self.log_probs.extend_from_slice(&act.action_log_probs);
        self.values.extend_from_slice(&act.values);
        if let Some(g) = &act.glimpse_locations {
            self.glimpse_locations.extend_from_slice(g);
        }
        if let (Some(l), Some(lp)) = (&act.locations, &act.location_log_probs) {
            self.locations.extend_from_slice(l);
            self.location_log_probs.extend_from_slice(lp);
        }
    }

    /// Ends the rollout: `last_starts` are the start flags of the frames after its last
    /// step.
    ///
    /// # Panics
    /// If `last_starts` does not have one flag per env.
    pub fn finish(&mut self, last_starts: &[bool]) {
        assert_eq!(last_starts.len(), self.num_envs, "one start flag per env");
        self.last_starts = last_starts.to_vec();
    }

    /// Whether the frame after `step` of `env` starts a new episode, so that the location
    /// chosen at that step is never glimpsed (the new episode's first frame is glimpsed at
    /// the centre) and the location loss leaves it out. Past the last step it reads
    /// [`last_starts`](Self::last_starts) (false before [`finish`](Self::finish)).
    pub fn next_start(&self, step: usize, env: usize) -> bool {
        if step + 1 < self.num_steps {
            self.starts[(step + 1) * self.num_envs + env]
        } else {
            self.last_starts.get(env).copied().unwrap_or(false)
        }
    }

    /// Sequences in the rollout, `N * chunks`.
    pub fn num_sequences(&self) -> usize {
        self.num_envs * self.chunks.max(1)
    }

    /// Steps per sequence, `T / chunks`.
    pub fn sequence_length(&self) -> usize {
        self.num_steps / self.chunks.max(1)
    }

    /// The sequences `seqs` (env `e` of chunk `c` is `c * N + e`; with one chunk, envs),
    /// time-major, each from the recurrent state at its start.
    ///
    /// # Panics
    /// If a sequence is out of range.
    pub fn minibatch(&self, seqs: &[usize]) -> Minibatch {
        let (n, len) = (self.num_envs, self.sequence_length());
        let pairs: Vec<(usize, usize)> = seqs.iter().map(|&s| ((s / n) * len, s % n)).collect();
        assert!(
            seqs.iter().all(|&s| s < self.num_sequences()),
            "sequence out of range"
        );
        let actions = match &self.actions {
            Actions::Discrete(a) => Actions::Discrete(gather(a, n, 1, len, &pairs)),
            Actions::Continuous { dim, values } => Actions::Continuous {
                dim: *dim,
                values: gather(values, n, *dim, len, &pairs),
            },
        };
        let initial_state = if self.chunks <= 1 {
            self.initial_state.select(seqs)
        } else {
            RecurrentState::cat(
                seqs.iter()
                    .map(|&s| {
                        let c = s / n;
                        let state = if c == 0 {
                            &self.initial_state
                        } else {
                            &self.chunk_states[c - 1]
                        };
                        state.select(&[s % n])
                    })
                    .collect(),
            )
        };
        Minibatch {
            envs: seqs.to_vec(),
            frames: gather(&self.frames, n, self.frame_len, len, &pairs),
            frames_f32: gather(&self.frames_f32, n, self.frame_len, len, &pairs),
            starts: gather(&self.starts, n, 1, len, &pairs),
            actions,
            glimpse_locations: gather(&self.glimpse_locations, n, 1, len, &pairs),
            locations: gather(&self.locations, n, 1, len, &pairs),
            initial_state,
            log_probs: gather(&self.log_probs, n, 1, len, &pairs),
            location_log_probs: gather(&self.location_log_probs, n, 1, len, &pairs),
            location_mask: if self.locations.is_empty() {
                Vec::new()
            } else {
                (0..len)
                    .flat_map(|t| pairs.iter().map(move |&(start, e)| (start + t, e)))
                    .map(|(step, e)| if self.next_start(step, e) { 0.0 } else { 1.0 })
                    .collect()
            },
            values: gather(&self.values, n, 1, len, &pairs),
            advantages: gather(&self.advantages, n, 1, len, &pairs),
            returns: gather(&self.returns, n, 1, len, &pairs),
            num_steps: len,
        }
    }
}

impl Rollout {
    /// The paper's CarRacing minibatch (`quirks.steps_as_sequence`): the one env's steps
    /// `steps`, in the order given (shuffled by the caller), as *one* sequence replayed from
    /// the rollout's initial recurrent state with the steps' own start flags, as the paper's
    /// CarRacing scripts feed a minibatch of shuffled steps through their LSTMs.
    ///
    /// # Panics
    /// If the rollout has more than one env or a step is out of range.
    pub fn steps_as_sequence(&self, steps: &[usize]) -> Minibatch {
        assert_eq!(
            self.num_envs, 1,
            "steps as one sequence need a one-env rollout"
        );
        assert!(
            steps.iter().all(|&s| s < self.num_steps),
            "step out of range"
        );
        // Each step a sequence of length 1, in order: the same values as one time-major
        // sequence of those steps.
        let pairs: Vec<(usize, usize)> = steps.iter().map(|&s| (s, 0)).collect();
        let actions = match &self.actions {
            Actions::Discrete(a) => Actions::Discrete(gather(a, 1, 1, 1, &pairs)),
            Actions::Continuous { dim, values } => Actions::Continuous {
                dim: *dim,
                values: gather(values, 1, *dim, 1, &pairs),
            },
        };
        Minibatch {
            envs: vec![0],
            frames: gather(&self.frames, 1, self.frame_len, 1, &pairs),
            frames_f32: gather(&self.frames_f32, 1, self.frame_len, 1, &pairs),
            starts: gather(&self.starts, 1, 1, 1, &pairs),
            actions,
            glimpse_locations: gather(&self.glimpse_locations, 1, 1, 1, &pairs),
            locations: gather(&self.locations, 1, 1, 1, &pairs),
            initial_state: self.initial_state.clone(),
            log_probs: gather(&self.log_probs, 1, 1, 1, &pairs),
            location_log_probs: gather(&self.location_log_probs, 1, 1, 1, &pairs),
            location_mask: if self.locations.is_empty() {
                Vec::new()
            } else {
                steps
                    .iter()
                    .map(|&s| if self.next_start(s, 0) { 0.0 } else { 1.0 })
                    .collect()
            },
            values: gather(&self.values, 1, 1, 1, &pairs),
            advantages: gather(&self.advantages, 1, 1, 1, &pairs),
            returns: gather(&self.returns, 1, 1, 1, &pairs),
            num_steps: steps.len(),
        }
    }
}

impl Minibatch {
    /// The batch the agent evaluates.
    pub fn batch(&self) -> SequenceBatch<'_> {
        SequenceBatch {
            frames: if self.frames_f32.is_empty() {
                Frames::U8(&self.frames)
            } else {
                Frames::F32(&self.frames_f32)
            },
            num_steps: self.num_steps,
            num_envs: self.envs.len(),
            dones: &self.starts,
            actions: ActionsRef::from(&self.actions),
            glimpse_locations: (!self.glimpse_locations.is_empty())
                .then_some(self.glimpse_locations.as_slice()),
            locations: (!self.locations.is_empty()).then_some(self.locations.as_slice()),
            initial_state: &self.initial_state,
        }
    }
}
