"""Unit tests of the worker's own wrappers (run by tests/python_units.rs)."""

import struct
import unittest

import numpy as np

import gbac_worker as w


class FakeGame:
    """Frames 1, 2, 3, ... (every pixel equal to the frame number, except pixel 0 which
    counts down), reward = frame number, done at frame `end`."""

    def __init__(self, end=100):
        self.t = 0
        self.end = end

    def step_once(self, action):
        self.t += 1
        frame = np.full((2, 2, 3), self.t, dtype=np.uint8)
        frame[0, 0, 0] = 200 - self.t
        done = self.t >= self.end
        return frame, float(self.t), done, False, 3


class MaxAndSkipTest(unittest.TestCase):
    def test_maximum_of_the_last_two_frames_and_summed_reward(self):
        game, skip = FakeGame(), w.MaxAndSkip(4)
        frame, reward, terminated, truncated, lives = skip.step(game.step_once, 0)
        self.assertEqual(game.t, 4)
        self.assertEqual(reward, 1 + 2 + 3 + 4)
        self.assertEqual(frame[1, 1, 1], 4)
        self.assertEqual(frame[0, 0, 0], 200 - 3, "the max of frames 3 and 4")
        self.assertFalse(terminated or truncated)
        self.assertEqual(lives, 3)

    def test_an_early_end_returns_the_final_frame_as_is(self):
        game, skip = FakeGame(end=6), w.MaxAndSkip(4)
        skip.step(game.step_once, 0)
        frame, reward, terminated, _, _ = skip.step(game.step_once, 0)
        self.assertTrue(terminated)
        self.assertEqual(game.t, 6)
        self.assertEqual(reward, 5 + 6)
        self.assertEqual(frame[0, 0, 0], 200 - 6, "not pooled with a stale frame")

    def test_skip_one_is_the_plain_step(self):
        game, skip = FakeGame(), w.MaxAndSkip(1)
        frame, reward, _, _, _ = skip.step(game.step_once, 0)
        self.assertEqual((game.t, reward, frame[0, 0, 0]), (1, 1.0, 199))


class FakeAtari:
    """A raw game for ReferenceAtari: 2x2 RGB frames; step t (from 1 after a reset) loses a
    life from step `life_lost` on and ends the game at step `game_over`, whose episode
    record is (t, t)."""

    layout = "hwc"

    def __init__(self, life_lost, game_over, fire):
        self.meanings = ["NOOP", "FIRE", "RIGHT", "LEFT"] if fire else ["NOOP", "RIGHT", "LEFT"]
        self.life_lost, self.game_over = life_lost, game_over
        self.t = 0
        self.resets = 0

    def reset(self, seed):
        self.t = 0
        self.resets += 1
        return np.zeros((2, 2, 3), np.uint8), 3

    def step(self, action):
        self.t += 1
        lives = 2 if self.t >= self.life_lost else 3
        over = self.t == self.game_over
        episode = (float(self.t), self.t) if over else None
        return np.full((2, 2, 3), self.t, np.uint8), 1.0, over, False, lives, episode


class ReferenceAtariTest(unittest.TestCase):
    def test_a_game_ending_in_the_reset_no_op_is_recorded(self):
        game = FakeAtari(life_lost=3, game_over=4, fire=False)
        env = w.ReferenceAtari(game)
        env.reset(1)
        self.assertEqual(env.step(0)[3], [])
        self.assertEqual(env.step(0)[3], [])
        # Step 3 loses a life; the reset's no-op (step 4) ends the game.
        _, _, done, episodes = env.step(0)
        self.assertTrue(done)
        self.assertEqual(episodes, [(4.0, 4)])
        self.assertEqual(game.resets, 2, "the game restarted after it ended")
        self.assertEqual(env.step(0)[3], [], "recorded once")

    def test_a_game_ending_in_the_reset_fire_is_recorded(self):
        game = FakeAtari(life_lost=3, game_over=5, fire=True)
        env = w.ReferenceAtari(game)
        env.reset(1)  # FIRE (step 1), then action 2 (step 2)
        # Step 3 loses a life; the reset's no-op is step 4, its FIRE step 5 ends the game.
        _, _, done, episodes = env.step(3)
        self.assertTrue(done)
        self.assertEqual(episodes, [(5.0, 5)])
        self.assertEqual(game.resets, 2)

    def test_an_episode_ending_in_a_step_is_recorded_once(self):
        game = FakeAtari(life_lost=100, game_over=3, fire=False)
        env = w.ReferenceAtari(game)
        env.reset(1)
        env.step(0)
        env.step(0)
        _, _, done, episodes = env.step(0)
        self.assertTrue(done)
        self.assertEqual(episodes, [(3.0, 3)])


class SeededGame(w.Game):
    """A raw continuous game whose frames follow from its reset seed and its actions (or,
    with `fixed=False`, from a generator of its own that no seed reaches); ends at step 5.
    An unseeded reset goes on with the generator of the last seeded one, as envpool's games
    do."""

    layout = "hwc"
    shape = (2, 2, 3)
    action = {"low": [-1.0], "high": [1.0]}
    meanings = []

    def __init__(self, fixed=True):
        self.fixed = fixed
        self.own = np.random.default_rng()
        self.resets = []

    def reset(self, seed):
        self.resets.append(seed)
        if not self.fixed:
            self.value = int(self.own.integers(251))
        elif seed is None:
            self.value = int(self.rng.integers(251))
        else:
            self.rng = np.random.default_rng(seed)
            self.value = seed % 251
        self.t = 0
        return np.full(self.shape, self.value, np.uint8), -1

    def step(self, action):
        self.t += 1
        self.value = (self.value * 7 + int(float(action[0]) * 10) + 3) % 251
        done = self.t == 5
        return np.full(self.shape, self.value, np.uint8), 1.0, done, False, -1, None


class ReplayedTest(unittest.TestCase):
    def test_a_replayed_game_steps_on_like_the_original_across_resets(self):
        a = w.Replayed(SeededGame())
        a.reset(7)
        acts = [np.array([x], np.float32) for x in (0.1, -0.5, 0.9, 0.3, -1.0, 0.2, 0.4)]
        for x in acts[:3]:
            a.step(x)
        state = a.save()
        b = w.Replayed(SeededGame())
        b.reset(123)
        b.load(state)
        self.assertEqual(b.game.resets[-1], 7, "replayed from the saved reset's seed")
        for x in acts[3:5]:
            fa, fb = a.step(x)[0].copy(), b.step(x)[0].copy()
            np.testing.assert_array_equal(fa, fb)
        # The episode ended: the next reset takes the stream's next seed, on both.
        self.assertEqual(a.reset(None)[0].tolist(), b.reset(None)[0].tolist())
        self.assertEqual(a.game.resets[-1], b.game.resets[-1])
        self.assertNotIn(a.game.resets[-1], (None, 7))
        # Saved after that unseeded reset, the replay starts from its seed.
        a.step(acts[5])
        c = w.Replayed(SeededGame())
        c.load(a.save())
        np.testing.assert_array_equal(a.step(acts[6])[0], c.step(acts[6])[0])

    def test_games_reseed_after_replay_steps_and_replay_their_unseeded_resets(self):
        # Episodes of 5 steps; a seeded reset once 8 steps were played since the last one.
        a = w.Replayed(SeededGame(), replay_steps=8)
        never_saved = w.Replayed(SeededGame(), replay_steps=8)
        acts = [np.array([((t * 3) % 7 - 3) / 3], np.float32) for t in range(12)]
        for g in (a, never_saved):
            g.reset(7)
            for x in acts[:5]:
                g.step(x)
            g.reset(None)
        self.assertEqual(a.game.resets, [7, None], "5 < 8 steps: the game's own generator")
        for x in acts[5:8]:
            a.step(x)
            never_saved.step(x)
        state = a.save()
        b = w.Replayed(SeededGame(), replay_steps=8)
        b.reset(123)
        b.load(state)
        self.assertEqual(b.game.resets, [123, 7, None], "both episodes replayed")
        for x in acts[8:10]:
            frames = [g.step(x)[0].copy() for g in (a, b, never_saved)]
            np.testing.assert_array_equal(frames[0], frames[1])
            np.testing.assert_array_equal(frames[0], frames[2])
        # 10 >= 8 steps since the seeded reset: the next reset takes the stream's next seed.
        firsts = [g.reset(None)[0].tolist() for g in (a, b, never_saved)]
        self.assertEqual(firsts[0], firsts[1])
        self.assertEqual(firsts[0], firsts[2], "saving does not change the games")
        self.assertNotIn(a.game.resets[-1], (None, 7))
        self.assertEqual(a.game.resets[-1], b.game.resets[-1])

    def test_a_version_1_replay_still_loads(self):
        import pickle

        a = w.Replayed(SeededGame())
        a.reset(7)
        for x in (0.1, -0.5):
            a.step(np.array([x], np.float32))
        saved = pickle.loads(a.save())
        old = {k: v for k, v in saved.items() if k != "episodes"}
        old.update(replay=1, actions=saved["episodes"][0])
        b = w.Replayed(SeededGame())
        b.load(pickle.dumps(old))
        x = np.array([0.3], np.float32)
        np.testing.assert_array_equal(a.step(x)[0], b.step(x)[0])

    def test_a_game_that_does_not_repeat_itself_is_named(self):
        a = w.Replayed(SeededGame(fixed=False))
        a.reset(7)
        a.step(np.array([0.5], np.float32))
        state = a.save()
        b = w.Replayed(SeededGame(fixed=False))
        with self.assertRaisesRegex(w.WorkerError, "does not repeat itself"):
            # 1 in 251 that the frames agree by chance: try a few times.
            for _ in range(3):
                b.load(state)

    def test_a_game_never_reset_has_nothing_to_save(self):
        with self.assertRaisesRegex(w.WorkerError, "never reset"):
            w.Replayed(SeededGame()).save()


class HelpersTest(unittest.TestCase):
    def test_clip_action_maps_nan_to_zero_then_clips(self):
        low, high = np.array([-1, 0, 0], np.float32), np.ones(3, np.float32)
        got = w._clip_action(np.array([np.nan, 2.0, -3.0], np.float32), low, high)
        np.testing.assert_array_equal(got, [0.0, 1.0, 0.0])

    def test_envpool_ids(self):
        self.assertEqual(w._envpool_task("PongNoFrameskip-v4"), "Pong-v5")
        self.assertEqual(w._envpool_task("ALE/SpaceInvaders-v5"), "SpaceInvaders-v5")
        self.assertEqual(w._envpool_task("Breakout-v5"), "Breakout-v5")

    def test_close_matches(self):
        names = ["PongNoFrameskip-v4", "Pong-v5", "CarRacing-v3"]
        self.assertIn("PongNoFrameskip-v4", w._close_matches("PongNoFrameSkip-v4", names))

    def test_opencv_gray_matches_the_rust_doc_example(self):
        rgb = np.array([[[255, 0, 0], [0, 255, 0], [0, 0, 255], [10, 20, 30]]], np.uint8)
        self.assertEqual(w._opencv_gray(rgb, "hwc").tolist(), [[76, 150, 29, 18]])

    def test_step_record_layout(self):
        self.assertEqual(w.STEP_REPLY.size, 31)
        packed = w.STEP_REPLY.pack(1.5, True, False, -1, True, -21.0, 3056)
        self.assertEqual(struct.unpack("<dBBiBdQ", packed), (1.5, 1, 0, -1, 1, -21.0, 3056))


if __name__ == "__main__":
    unittest.main()
