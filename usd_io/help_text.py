"""The command line's longer help texts (usd_io.cli builds its parser with them)."""

RESAMPLE_HELP = """\
Resample every SkelAnimation of INPUT (or the one --prim names) to --fps and write OUTPUT.

Output sample times, in the stage's time codes: t0 + k * timeCodesPerSecond / FPS for
k = 0, 1, ... up to the first one at or after t1, where [t0, t1] is the animation's key
range over all its attributes: the clip always ends on its last pose (USD holds it past t1),
and an authored endTimeCode is moved out to the last sample. framesPerSecond becomes FPS.
A sample time within float drift of a key time (exporters write 1.0000000521540642 * k)
counts as that key time, for every method.

Rotations use --method. The default, slerp, is the value USD itself shows between two
quatf samples, so the bake matches what any USD viewer displays. Translations, scales
and blend shape weights are linear for lerp/nlerp/slerp, held for held, and a C1 cubic
for bezier. Attributes with a single sample or only a default are copied unchanged.
Only the keys the samples read are read and checked (a sample's two keys, or the key it
lands on: retiming 120 fps to 24 reads a fifth of them; the Bezier reads every key unless
every sample lands on one); `warpquat info` checks every key.

OUTPUT is INPUT with only those time samples and framesPerSecond changed; everything
else (prims, attributes, relationships, metadata, variants, sublayers) is kept. The
format follows OUTPUT's extension (.usda, .usdc, .usdz; .usd keeps the input's). The
write is atomic and the input is never modified (OUTPUT = INPUT needs --in-place): an
interrupted run (Ctrl-C, SIGTERM, SIGHUP, a full disk) leaves the previous OUTPUT, and a
killed one's temporary is removed by the next run into the same folder. The output's size
is estimated first; a rate whose output cannot fit the free disk (or, in one layer,
memory) is refused with the estimate. Outputs of over 1 GiB of samples (huge rigs) are
written as USD value clips in a folder beside OUTPUT, in bounded memory; see --clip-frames.
The root layer's customLayerData records what made it (warpquat: version, options, the
input's XXH3-128 digest), which batch reruns compare.
"""

BATCH_HELP = """\
Resample every USD file that INPUTS name (files, directories searched recursively, glob
patterns) into DIR, mirroring the input tree below each directory or pattern (a file named
on its own goes to DIR/NAME). Two inputs that would write the same output are refused
before any work, naming them. Files inside DIR are not inputs.

One Dask task per file; without --scheduler a local cluster of --jobs worker processes
runs them, and with --jobs 1 this process runs them one after another (no cluster to
start: the fastest for small files; a file that crashes USD itself then ends the batch,
where a cluster's worker would be restarted). Without --jobs, a batch of up to 64 MiB of
input runs in this process and a larger one on one worker per core; the choice and its
reason are printed first. A bad file does not stop the
batch: it is one line of the final table with its reason, and the exit code is 1. Ctrl-C
(or SIGTERM) stops it: the table of what finished is printed and --report written, exit
130 (143).

Reruns: an output is current when its stamp (customLayerData, written by resample and
batch) says it was made from the same input content (XXH3-128; the input's size and
modification time, when both match, stand in for it) with the same --fps, --method,
--prim and --clip-frames by the same warpquat version. Current outputs are skipped, every
other one is made again; --force redoes them all. An interrupted batch resumes there.

Where GPUs are present each local worker is pinned to one (worker i to GPU i mod count);
a farm's workers use GPU 0 of what CUDA_VISIBLE_DEVICES shows.
"""

REPORT_HELP = """\
Compare a resampled OUTPUT with its INPUT, per animation and joint, worst first:

  sample error  the largest angle between OUTPUT's samples and what USD shows for INPUT at
                the same times: is each output sample what a viewer showed before?
  key loss      the largest angle between what USD shows for OUTPUT at INPUT's key times
                and the keys: what resampling lost (a lower rate, or another curve, cuts
                the corners the keys made); a Bezier passes through every key it samples,
                yet loses what lies between its samples
  vel. jump     the largest jump of OUTPUT's angular velocity at the input's keys

Gates: exit 3 when any joint exceeds --max-sample-error or --max-key-loss (degrees). Every
animation of INPUT with rotation keys must be in OUTPUT with the same joints; anything
that cannot be compared is an error (exit 1), never a pass.
"""

REDUCE_HELP = """\
Keep the fewest time codes of every SkelAnimation of INPUT (or the one --prim names) such
that what USD shows for OUTPUT, with its own interpolation (linear; shortest-path SLERP for
rotations), stays within the bound at every time code of INPUT. Rotations, translations
and scales each keep their own time codes, shared by all joints, as UsdSkel stores them;
kept time codes are INPUT's, with INPUT's values.

The error is ACL's, in world space: for each joint of each Skeleton bound to the animation
(skel:animationSource), its world origin and the three points --shell along its world axes
(FK through the Skeleton's topology, restTransforms for joints the animation does not
drive, then the Skeleton prim's local-to-world); the error is the largest distance between
INPUT's and OUTPUT's points over joints, points and time codes. Animations bound to no
Skeleton keep each joint's rotation within --max-angle and its translation within
--max-error instead.

DIST is a number in the stage's units, or one with a unit: 0.1mm, 0.01cm, 0.0001m. The
defaults, ACL's, are 0.01cm and 3cm, converted with the stage's metersPerUnit.

Everything else in the layer is unchanged; the write is atomic and the input is never
modified (OUTPUT = INPUT needs --in-place). Bad input gets the same messages as resample.
"""

METHOD_HELP = {
    "held": "the key at or before each time (stepped)",
    "lerp": "component-wise, shortest path, not unit length",
    "nlerp": "normalised lerp: cheap, speeds up mid-interval",
    "slerp": "great arc at constant angular speed; what USD shows (default)",
    "bezier": "Shoemake's Bezier of SLERPs: passes through the keys, C1 in time",
}
