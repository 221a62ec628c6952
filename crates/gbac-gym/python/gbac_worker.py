"""gbac's environment worker.

A Rust process starts this script and talks to it over stdin/stdout with a small
length-prefixed binary protocol (crates/gbac-gym/src/protocol.rs holds the other half):

    request: u32 length | u8 opcode | body
    reply:   u32 length | u8 status (0 ok, 1 error) | body (error: the traceback, UTF-8)

A step request for n games gets n replies, one per game as it is stepped.

All integers are little-endian. The worker hosts several games ("slots"); each game is
the part of the paper's wrapper stack that runs at the emulator's frame rate: the raw
environment, episode statistics over the whole game and no-op resets (Atari), action
clipping (CarRacing) and max-and-skip. Everything above it runs in Rust.

    python gbac_worker.py              serve the protocol on stdin/stdout
    python gbac_worker.py bench ...    time the whole stack in this process, for comparison
"""

import difflib
import json
import os
import signal
import struct
import sys
import time
import traceback

PROTOCOL = 3
OP_HELLO, OP_MAKE, OP_RESET, OP_STEP, OP_CLOSE, OP_SAVE, OP_LOAD = 0, 1, 2, 3, 4, 5, 6
OK, ERROR = 0, 1

os.environ.setdefault("PYGAME_HIDE_SUPPORT_PROMPT", "1")

import numpy as np  # noqa: E402


class WorkerError(Exception):
    """An error whose message is the whole story (no traceback needed)."""


def _import_gymnasium():
    import gymnasium as gym

    try:
        import ale_py

        gym.register_envs(ale_py)
    except ImportError:
        pass
    return gym


def _close_matches(name, names):
    matches = difflib.get_close_matches(name, list(names), n=5, cutoff=0.5)
    if not matches:
        lowered = name.lower()
        matches = sorted(n for n in names if lowered[:4] in n.lower())[:5]
    return matches


def _unknown(name, names, backend):
    matches = _close_matches(name, names)
    hint = f"; close matches: {', '.join(matches)}" if matches else ""
    return WorkerError(f"unknown {backend} env id '{name}'{hint}")


class MaxAndSkip:
    """Repeats an action `skip` times; returns the summed reward and the pixel-wise maximum
    of the last two frames. An episode that ends early returns its final frame as it is
    (gbac-envs' MaxAndSkip does the same)."""

    def __init__(self, skip):
        self.skip = skip
        self.previous = None
        self.frame = None

    def step(self, step_once, action):
        reward = 0.0
        has_previous = False
        for i in range(self.skip):
            obs, r, terminated, truncated, lives = step_once(action)
            reward += r
            if terminated or truncated or i + 1 == self.skip:
                if self.frame is None or self.frame.shape != obs.shape:
                    self.frame = np.empty_like(obs)
                    self.previous = np.empty_like(obs)
                if has_previous:
                    np.maximum(obs, self.previous, out=self.frame)
                else:
                    np.copyto(self.frame, obs)
                return self.frame, reward, terminated, truncated, lives
            if i + 2 == self.skip:
                if self.previous is None or self.previous.shape != obs.shape:
                    self.previous = np.empty_like(obs)
                    self.frame = np.empty_like(obs)
                np.copyto(self.previous, obs)
                has_previous = True
        raise AssertionError("the last repeat returns")


class Game:
    """One hosted game: reset(seed) -> (frame, lives); step(action) -> (frame, reward,
    terminated, truncated, lives, episode or None)."""

    layout = "hwc"

    def spec(self):
        return {
            "layout": self.layout,
            "shape": list(self.shape),
            "action": self.action,
            "meanings": self.meanings,
            "savable": type(self).save is not Game.save,
        }

    def save(self):
        raise WorkerError(f"{type(self).__name__} games cannot be saved")

    def load(self, state):
        raise WorkerError(f"{type(self).__name__} games cannot be restored")


class GymnasiumAtari(Game):
    """gymnasium + ale-py: episode statistics on the raw game, no-op reset, max-and-skip."""

    def __init__(self, env_id, noop_max, skip, kwargs):
        gym = _import_gymnasium()
        if env_id not in gym.registry:
            raise _unknown(env_id, gym.registry.keys(), "gymnasium")
        self.env = gym.make(env_id, **kwargs)
        unwrapped = self.env.unwrapped
        if not hasattr(unwrapped, "ale"):
            raise WorkerError(f"'{env_id}' is not an ALE (Atari) game")
        if unwrapped._frameskip != 1:
            raise WorkerError(
                f"'{env_id}' skips frames itself (frameskip={unwrapped._frameskip}); use its "
                f"NoFrameskip-v4 id, gbac does the skipping"
            )
        self.noop_max = noop_max
        self.skip = MaxAndSkip(skip)
        self.shape = self.env.observation_space.shape
        self.action = {"discrete": int(self.env.action_space.n)}
        self.meanings = list(unwrapped.get_action_meanings())
        if noop_max > 0 and self.meanings[0] != "NOOP":
            raise WorkerError(f"no-op resets need action 0 to be NOOP, got {self.meanings}")
        self.episode_return = 0.0
        self.episode_length = 0
        self.episode = None

    def _step_once(self, action):
        obs, reward, terminated, truncated, info = self.env.step(action)
        self.episode_return += float(reward)
        self.episode_length += 1
        if terminated or truncated:
            self.episode = (self.episode_return, self.episode_length)
        return obs, float(reward), terminated, truncated, int(info["lives"])

    def reset(self, seed):
        self.episode_return = 0.0
        self.episode_length = 0
        obs, info = self.env.reset(seed=seed)
        lives = int(info["lives"])
        if self.noop_max > 0:
            noops = int(self.env.unwrapped.np_random.integers(1, self.noop_max + 1))
            for _ in range(noops):
                obs, _, terminated, truncated, lives = self._step_once(0)
                if terminated or truncated:
                    self.episode_return = 0.0
                    self.episode_length = 0
                    obs, info = self.env.reset()
                    lives = int(info["lives"])
        self.episode = None
        return obs, lives

    def save(self):
        """The emulator (with its RNG), the no-op generator and the episode counters."""
        import pickle

        unwrapped = self.env.unwrapped
        return pickle.dumps(
            {
                "ale": unwrapped.clone_state(include_rng=True),
                "np_random": unwrapped.np_random.bit_generator.state,
                "episode": (self.episode_return, self.episode_length),
            }
        )

    def load(self, state):
        import pickle

        saved = pickle.loads(state)
        unwrapped = self.env.unwrapped
        unwrapped.restore_state(saved["ale"])
        unwrapped.np_random.bit_generator.state = saved["np_random"]
        self.episode_return, self.episode_length = saved["episode"]
        self.episode = None

    def step(self, action):
        self.episode = None
        frame, reward, terminated, truncated, lives = self.skip.step(self._step_once, action)
        episode = self.episode
        if episode is not None:
            self.episode_return = 0.0
            self.episode_length = 0
        return frame, reward, terminated, truncated, lives, episode


def _clip_action(action, low, high):
    return np.clip(np.nan_to_num(action, nan=0.0), low, high)


class ContinuousGame(Game):
    """A game with box actions, clipped here (NaN -> 0), and max-and-skip here; subclasses
    set `self.env` and give `_step_once` and `reset`."""

    def _init_box(self, env_id, skip):
        space = self.env.action_space
        if not hasattr(space, "low"):
            raise WorkerError(f"'{env_id}' has discrete actions; CarRacing needs continuous ones")
        self.low = space.low.astype(np.float32)
        self.high = space.high.astype(np.float32)
        self.skip = MaxAndSkip(skip)
        self.shape = self.env.observation_space.shape
        self.action = {"low": self.low.tolist(), "high": self.high.tolist()}
        self.meanings = []

    def step(self, action):
        action = _clip_action(action, self.low, self.high)
        frame, reward, terminated, truncated, _ = self.skip.step(self._step_once, action)
        return frame, reward, terminated, truncated, -1, None


class GymnasiumCarRacing(ContinuousGame):
    """gymnasium's Box2D CarRacing: action clipping (NaN -> 0), max-and-skip."""

    def __init__(self, env_id, skip, kwargs):
        gym = _import_gymnasium()
        if env_id not in gym.registry:
            raise _unknown(env_id, gym.registry.keys(), "gymnasium")
        self.env = gym.make(env_id, **kwargs)
        self._init_box(env_id, skip)

    def _step_once(self, action):
        obs, reward, terminated, truncated, _ = self.env.step(action)
        return obs, float(reward), terminated, truncated, -1

    def reset(self, seed):
        obs, _ = self.env.reset(seed=seed)
        return obs, -1


def _envpool_task(env_id):
    """Maps gymnasium's Atari ids (PongNoFrameskip-v4, ALE/Pong-v5) to envpool's (Pong-v5)."""
    name = env_id.removeprefix("ALE/")
    for suffix in ("NoFrameskip-v4", "NoFrameskip-v0", "-v5", "-v4", "-v0"):
        if name.endswith(suffix):
            return name[: -len(suffix)] + "-v5"
    return name


class EnvpoolGame(Game):
    """One envpool instance of one env (`self.task`), so that resets happen when gbac asks
    (no autoreset off-by-one); a seeded reset rebuilds it with the seed."""

    def _open(self, env_id, task, kwargs):
        import envpool

        self.envpool = envpool
        if task not in envpool.list_all_envs():
            raise _unknown(env_id, envpool.list_all_envs(), "envpool")
        self.task = task
        self.kwargs = kwargs
        self.env = self._make(0)

    def _options(self):
        """envpool.make's task-specific options."""
        return {}

    def _make(self, seed):
        return self.envpool.make(
            self.task,
            env_type="gymnasium",
            num_envs=1,
            batch_size=1,
            num_threads=1,
            seed=int(seed % (2**31)),
            **self._options(),
            **self.kwargs,
        )

    def _reset(self, seed):
        if seed is not None:
            self.env.close()
            self.env = self._make(seed)
        return self.env.reset()


class EnvpoolAtari(EnvpoolGame):
    """envpool's C++ Atari with no-op reset and max-and-skip inside it, everything else off
    (gbac's Rust wrappers do it), full-size RGB frames."""

    layout = "chw"

    def __init__(self, env_id, noop_max, skip, kwargs):
        self.noop_max = noop_max
        self.frame_skip = skip
        self._open(env_id, _envpool_task(env_id), kwargs)
        self.shape = self.env.observation_space.shape
        self.action = {"discrete": int(self.env.action_space.n)}
        gym = _import_gymnasium()
        gym_id = self.task.removesuffix("-v5") + "NoFrameskip-v4"
        self.meanings = (
            list(gym.make(gym_id).unwrapped.get_action_meanings())
            if gym_id in gym.registry
            else []
        )
        self.action_buf = np.zeros(1, dtype=np.int32)
        self.episode_return = 0.0

    def _options(self):
        return {
            "stack_num": 1,
            "gray_scale": False,
            "img_height": 210,
            "img_width": 160,
            "episodic_life": False,
            "reward_clip": False,
            "use_fire_reset": False,
            "noop_max": max(self.noop_max, 1),
            "frame_skip": self.frame_skip,
            "repeat_action_probability": 0.0,
            "max_episode_steps": 108000 // self.frame_skip,
        }

    def reset(self, seed):
        obs, info = self._reset(seed)
        self.episode_return = 0.0
        return obs[0], int(info["lives"][0])

    def step(self, action):
        self.action_buf[0] = action
        obs, reward, terminated, truncated, info = self.env.step(self.action_buf)
        reward = float(reward[0])
        self.episode_return += reward
        terminated, truncated = bool(terminated[0]), bool(truncated[0])
        episode = None
        if terminated or truncated:
            frames = int(info["elapsed_step"][0]) * self.frame_skip
            episode = (self.episode_return, frames)
            self.episode_return = 0.0
        return obs[0], reward, terminated, truncated, int(info["lives"][0]), episode


class EnvpoolCarRacing(EnvpoolGame, ContinuousGame):
    """envpool's C++ CarRacing (one frame per step) with action clipping and max-and-skip
    here, as for gymnasium."""

    def __init__(self, env_id, skip, kwargs):
        self._open(env_id, env_id, kwargs)
        self._init_box(env_id, skip)
        self.action_buf = np.zeros((1, len(self.low)), dtype=np.float32)

    def _step_once(self, action):
        self.action_buf[0] = action
        obs, reward, terminated, truncated, _ = self.env.step(self.action_buf)
        return obs[0], float(reward[0]), bool(terminated[0]), bool(truncated[0]), -1

    def reset(self, seed):
        obs, _ = self._reset(seed)
        return obs[0], -1


class Replayed(Game):
    """Exact save and restore for a game that cannot clone its state (Box2D CarRacing on
    gymnasium and on envpool, envpool's Atari games): its state is the seed of its last
    seeded reset and the actions since.

    Resets are seeded from a stream: a reset asked with a seed takes it, and starts a stream
    of seeds drawn from it; a reset asked without one (after an episode ends) takes the
    stream's next seed, unless fewer than `replay_steps` actions were played since the last
    seeded reset: then the game resets unseeded, going on with its own generator, as a game
    that is never reseeded does (envpool rebuilds its instance for a seed, ~0.3 s). Which
    resets are seeded depends only on the steps played, so a run gives the same games
    whenever it is saved. `save` keeps the seeded reset's seed, the stream's state, the
    actions of every episode since and a hash of the last frame; `load` resets the game with
    that seed, plays the episodes again (unseeded resets between them) and checks the frame
    against the hash, so a game that does not repeat itself is named, not resumed wrong.
    Saving costs nothing while playing (the actions are kept as they come); loading replays
    at most `replay_steps` actions and one episode."""

    def __init__(self, game, replay_steps=0):
        self.game = game
        self.replay_steps = int(replay_steps)
        self.layout = game.layout
        self.shape = game.shape
        self.action = game.action
        self.meanings = game.meanings
        self.stream = None
        self.reset_seed = None
        # The actions of each episode since the seeded reset, the last one under way.
        self.episodes = [[]]
        self.frame = None

    def _keep(self, frame):
        if self.frame is None or self.frame.shape != frame.shape:
            self.frame = np.empty_like(frame)
        np.copyto(self.frame, frame)

    def _played(self):
        return sum(len(e) for e in self.episodes)

    def reset(self, seed):
        if seed is None and self.stream is not None and self._played() < self.replay_steps:
            self.episodes.append([])
            frame, lives = self.game.reset(None)
            self._keep(frame)
            return frame, lives
        if seed is not None:
            self.stream = np.random.default_rng(int(seed))
            self.reset_seed = int(seed)
        else:
            if self.stream is None:
                # Never seeded: a fresh stream (still saved, so the replay is exact).
                self.stream = np.random.default_rng()
            self.reset_seed = int(self.stream.integers(0, 2**31))
        self.episodes = [[]]
        frame, lives = self.game.reset(self.reset_seed)
        self._keep(frame)
        return frame, lives

    def step(self, action):
        if "discrete" in self.action:
            self.episodes[-1].append(int(action))
        else:
            self.episodes[-1].append(np.array(action, dtype="<f4", copy=True))
        out = self.game.step(action)
        self._keep(out[0])
        return out

    @staticmethod
    def _hash(frame):
        import hashlib

        return hashlib.blake2b(np.ascontiguousarray(frame).data, digest_size=16).hexdigest()

    def _bytes_of(self, actions):
        # One array of bytes an episode: the same game gives the same bytes, whatever history
        # (a load, a pickle round trip) its action objects have.
        if "discrete" in self.action:
            return np.asarray(actions, dtype="<i8").tobytes()
        dim = len(self.action["low"])
        return np.asarray(actions, dtype="<f4").reshape(len(actions), dim).tobytes()

    def save(self):
        import pickle

        if self.reset_seed is None:
            raise WorkerError("a game that was never reset has no state to save")
        return pickle.dumps(
            {
                "replay": 2,
                "reset_seed": self.reset_seed,
                "stream": self.stream.bit_generator.state,
                "episodes": [self._bytes_of(e) for e in self.episodes],
                "frame": self._hash(self.frame),
            }
        )

    def _actions_of(self, data):
        if "discrete" in self.action:
            return [int(a) for a in np.frombuffer(data, dtype="<i8")]
        dim = len(self.action["low"])
        return [row.copy() for row in np.frombuffer(data, dtype="<f4").reshape(-1, dim)]

    def load(self, state):
        import pickle

        saved = pickle.loads(state)
        if not isinstance(saved, dict) or saved.get("replay") not in (1, 2):
            raise WorkerError(f"not a saved {type(self.game).__name__} replay")
        # Version 1 held one episode's actions.
        raw = saved["episodes"] if saved["replay"] == 2 else [saved["actions"]]
        episodes = [self._actions_of(data) for data in raw]
        frame, _ = self.game.reset(saved["reset_seed"])
        for i, actions in enumerate(episodes):
            if i > 0:
                frame, _ = self.game.reset(None)
            for action in actions:
                frame = self.game.step(action)[0]
        if self._hash(frame) != saved["frame"]:
            played = sum(len(e) for e in episodes)
            raise WorkerError(
                f"{type(self.game).__name__}: resetting with seed {saved['reset_seed']} and "
                f"playing its {played} actions ({len(episodes)} episodes) again did not give "
                f"the saved frame: this game does not repeat itself, so it cannot be resumed "
                f"exactly"
            )
        self._keep(frame)
        self.stream = np.random.default_rng()
        self.stream.bit_generator.state = saved["stream"]
        self.reset_seed = saved["reset_seed"]
        self.episodes = episodes


# envpool's Atari games are reseeded (their instance rebuilt) at the first episode end after
# this many steps since the last seeded reset: the rebuild (~0.3 s) then costs a few percent
# of the stepping, and a load replays at most this many steps and one episode (0.7 ms each).
ENVPOOL_ATARI_REPLAY_STEPS = 10_000


def make_game(config):
    backend = config.get("backend", "gymnasium")
    kind = config["kind"]
    env_id = config["id"]
    skip = int(config.get("skip", 4))
    noop_max = int(config.get("noop_max", 30))
    kwargs = config.get("kwargs", {})
    if backend == "gymnasium":
        if kind == "atari":
            return GymnasiumAtari(env_id, noop_max, skip, kwargs)
        if kind == "car_racing":
            return Replayed(GymnasiumCarRacing(env_id, skip, kwargs))
    elif backend == "envpool":
        try:
            import envpool  # noqa: F401
        except ImportError as err:
            raise WorkerError(
                f"the envpool backend needs the envpool package ({err}); install it with "
                f"`{sys.executable} -m pip install envpool`"
            ) from None
        if kind == "atari":
            return Replayed(
                EnvpoolAtari(env_id, noop_max, skip, kwargs),
                replay_steps=int(config.get("replay_steps", ENVPOOL_ATARI_REPLAY_STEPS)),
            )
        if kind == "car_racing":
            return Replayed(EnvpoolCarRacing(env_id, skip, kwargs))
    raise WorkerError(f"unknown backend '{backend}' or game kind '{kind}'")


# ---------------------------------------------------------------------------------------
# The protocol.

HEADER = struct.Struct("<IB")
COUNT = struct.Struct("<I")
RESET_ITEM = struct.Struct("<IBQ")
RESET_REPLY = struct.Struct("<i")
STEP_REPLY = struct.Struct("<dBBiBdQ")
DISCRETE = struct.Struct("<i")


def _read_exact(fd, n):
    chunks = []
    while n > 0:
        chunk = os.read(fd, n)
        if not chunk:
            raise EOFError
        chunks.append(chunk)
        n -= len(chunk)
    return b"".join(chunks)


def _write_all(fd, parts):
    total = sum(len(p) for p in parts)
    written = os.writev(fd, parts)
    if written == total:
        return
    data = b"".join(bytes(p) for p in parts)[written:]
    while data:
        data = data[os.write(fd, data) :]


def _reply(fd, status, parts):
    length = 1 + sum(len(p) for p in parts)
    _write_all(fd, [HEADER.pack(length, status)] + parts)


def _step_all(fd_out, games, body):
    """Steps each listed game, answering each as soon as it is stepped (one reply per
    game, so that Rust reads one game's frame while the next is stepped). A game that
    raises gets an error reply; the others are still stepped and answered."""
    (n,) = COUNT.unpack_from(body, 1)
    items = []
    offset = 5
    for _ in range(n):
        (slot,) = COUNT.unpack_from(body, offset)
        offset += 4
        game = games[slot]
        if "discrete" in game.action:
            (action,) = DISCRETE.unpack_from(body, offset)
            offset += 4
        else:
            dim = len(game.action["low"])
            action = np.frombuffer(body, dtype="<f4", count=dim, offset=offset)
            offset += 4 * dim
        items.append((game, action))
    for game, action in items:
        try:
            frame, reward, terminated, truncated, lives, episode = game.step(action)
        except WorkerError as err:
            _reply(fd_out, ERROR, [str(err).encode()])
            continue
        except Exception:  # noqa: BLE001 - everything goes back to Rust
            _reply(fd_out, ERROR, [traceback.format_exc().encode()])
            continue
        ep_return, ep_length = episode if episode is not None else (0.0, 0)
        record = STEP_REPLY.pack(
            reward, bool(terminated), bool(truncated), lives, episode is not None, ep_return, ep_length
        )
        _reply(fd_out, OK, [record, np.ascontiguousarray(frame).data.cast("B")])


def serve(fd_in, fd_out):
    games = []
    while True:
        try:
            (length,) = COUNT.unpack(_read_exact(fd_in, 4))
            body = _read_exact(fd_in, length)
        except EOFError:
            return
        op = body[0]
        try:
            if op == OP_HELLO:
                _reply(fd_out, OK, [json.dumps({"protocol": PROTOCOL, "pid": os.getpid()}).encode()])
            elif op == OP_MAKE:
                game = make_game(json.loads(body[1:].decode()))
                games.append(game)
                spec = game.spec()
                spec["slot"] = len(games) - 1
                _reply(fd_out, OK, [json.dumps(spec).encode()])
            elif op == OP_RESET:
                (n,) = COUNT.unpack_from(body, 1)
                parts = []
                offset = 5
                for _ in range(n):
                    slot, has_seed, seed = RESET_ITEM.unpack_from(body, offset)
                    offset += RESET_ITEM.size
                    frame, lives = games[slot].reset(int(seed) if has_seed else None)
                    parts.append(RESET_REPLY.pack(lives))
                    parts.append(np.ascontiguousarray(frame).data.cast("B"))
                _reply(fd_out, OK, parts)
            elif op == OP_STEP:
                _step_all(fd_out, games, body)
            elif op == OP_SAVE:
                (slot,) = COUNT.unpack_from(body, 1)
                _reply(fd_out, OK, [games[slot].save()])
            elif op == OP_LOAD:
                (slot,) = COUNT.unpack_from(body, 1)
                games[slot].load(bytes(body[5:]))
                _reply(fd_out, OK, [])
            elif op == OP_CLOSE:
                _reply(fd_out, OK, [])
                return
            else:
                raise WorkerError(f"unknown opcode {op}")
        except WorkerError as err:
            _reply(fd_out, ERROR, [str(err).encode()])
        except Exception:  # noqa: BLE001 - everything goes back to Rust
            _reply(fd_out, ERROR, [traceback.format_exc().encode()])


def main_serve():
    # SIGINT is the trainer's to handle: it stops after its update and still needs this
    # worker to save the games. The worker runs in a process group of its own (a terminal's
    # Ctrl-C does not reach it); this covers a SIGINT sent to it by other means. It ends
    # when its stdin closes (the trainer closed it or is gone) or on SIGTERM.
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    # The protocol owns the original stdin/stdout; anything a library prints goes to stderr.
    fd_in = os.dup(0)
    fd_out = os.dup(1)
    devnull = os.open(os.devnull, os.O_RDONLY)
    os.dup2(devnull, 0)
    os.dup2(2, 1)
    sys.stdout = sys.stderr
    serve(fd_in, fd_out)


# ---------------------------------------------------------------------------------------
# In-process reference: the paper's whole Atari stack in Python, for the bridge's bench.

OPENCV_GRAY = (9798, 19235, 3735)


def _opencv_gray(frame, layout):
    f = frame.astype(np.uint32)
    r, g, b = (f[..., 0], f[..., 1], f[..., 2]) if layout == "hwc" else (f[0], f[1], f[2])
    return ((r * OPENCV_GRAY[0] + g * OPENCV_GRAY[1] + b * OPENCV_GRAY[2] + (1 << 14)) >> 15).astype(
        np.uint8
    )


class ReferenceAtari:
    """Episodic life, fire reset, reward clipping and grayscale around a Game, in Python.

    `step` returns the episode records of every game that ended since the last step: the
    step's own, and one that ended during the reset after it (a no-op after a lost life, or
    FIRE, can end the game)."""

    def __init__(self, game):
        self.game = game
        self.lives = 0
        self.real_done = True
        self.fire = len(game.meanings) >= 3 and game.meanings[1] == "FIRE"
        self.episodes = []

    def _record(self, episode):
        if episode is not None:
            self.episodes.append(episode)

    def _life_reset(self, seed):
        if self.real_done or seed is not None:
            self.real_done = False
            frame, lives = self.game.reset(seed)
        else:
            frame, _, terminated, truncated, lives, episode = self.game.step(0)
            self._record(episode)
            if terminated or truncated:
                frame, lives = self.game.reset(None)
        self.lives = lives
        return frame

    def reset(self, seed=None):
        frame = self._life_reset(seed)
        if self.fire:
            if self._step(1)[2]:
                self._life_reset(None)
            frame, _, done, _ = self._step(2)
            if done:
                frame = self._life_reset(None)
        return _opencv_gray(frame, self.game.layout)

    def _step(self, action):
        frame, reward, terminated, truncated, lives, episode = self.game.step(action)
        self._record(episode)
        self.real_done = terminated or truncated
        if 0 < lives < self.lives:
            terminated = True
        self.lives = lives
        return frame, reward, terminated or truncated, episode

    def step(self, action):
        frame, reward, done, _ = self._step(action)
        if done:
            frame = self.reset()
        else:
            frame = _opencv_gray(frame, self.game.layout)
        episodes, self.episodes = self.episodes, []
        return frame, float(np.sign(reward)), done, episodes


def main_bench(args):
    import argparse

    parser = argparse.ArgumentParser(prog="gbac_worker.py bench")
    parser.add_argument("--backend", default="gymnasium")
    parser.add_argument("--id", default="PongNoFrameskip-v4")
    parser.add_argument("--kind", default="atari")
    parser.add_argument("--envs", type=int, default=1)
    parser.add_argument("--steps", type=int, default=2000, help="agent steps per env")
    parser.add_argument("--seed", type=int, default=1)
    opts = parser.parse_args(args)
    config = {"backend": opts.backend, "kind": opts.kind, "id": opts.id}
    if opts.kind == "atari":
        envs = [ReferenceAtari(make_game(config)) for _ in range(opts.envs)]
        action = 0
    else:
        envs = [make_game(config) for _ in range(opts.envs)]
        action = np.array([0.0, 0.5, 0.0], dtype=np.float32)
    for i, env in enumerate(envs):
        env.reset(opts.seed + i)
    rng = np.random.default_rng(opts.seed)
    start = time.perf_counter()
    for _ in range(opts.steps):
        for env in envs:
            if opts.kind == "atari":
                action = int(rng.integers(0, env.game.action["discrete"]))
                done = env.step(action)[2]
            else:
                out = env.step(action)
                _opencv_gray(out[0], env.layout)
                done = out[2] or out[3]
                if done:
                    env.reset(None)
    elapsed = time.perf_counter() - start
    steps = opts.steps * opts.envs
    print(json.dumps({"agent_steps": steps, "seconds": elapsed, "steps_per_s": steps / elapsed}))


def main_reference(args):
    """Writes the frames of the whole Atari stack, run here in Python, for gbac's tests to
    compare with the Rust stack: the reset frame, then one frame per step of the actions
    `(7 t + 3) mod n`, resetting after each episode end. Prints one JSON line per step."""
    import argparse

    parser = argparse.ArgumentParser(prog="gbac_worker.py reference")
    parser.add_argument("--backend", default="gymnasium")
    parser.add_argument("--id", default="PongNoFrameskip-v4")
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--steps", type=int, default=100)
    parser.add_argument("--out", required=True, help="file for the raw gray frames")
    opts = parser.parse_args(args)
    env = ReferenceAtari(make_game({"backend": opts.backend, "kind": "atari", "id": opts.id}))
    n = env.game.action["discrete"]
    with open(opts.out, "wb") as out:
        out.write(env.reset(opts.seed).tobytes())
        for t in range(opts.steps):
            frame, reward, done, _ = env.step((7 * t + 3) % n)
            out.write(frame.tobytes())
            print(json.dumps({"reward": reward, "done": bool(done)}))


if __name__ == "__main__":
    if len(sys.argv) > 1 and sys.argv[1] == "bench":
        main_bench(sys.argv[2:])
    elif len(sys.argv) > 1 and sys.argv[1] == "reference":
        main_reference(sys.argv[2:])
    else:
        main_serve()
