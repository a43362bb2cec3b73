"""`terra-ros replay BAG`: publish a bag's messages over DDS with their original timing."""
from __future__ import annotations

from ..core import bagio


def add_parser(sub):
    p = sub.add_parser("replay", help="publish a bag over DDS with its original timing",
                       description="Publish a contract bag's messages (raw CDR) with their "
                                   "original timing, like `ros2 bag play`.")
    p.add_argument("bag", help="rosbag2 directory (metadata.yaml + .mcap)")
    p.add_argument("--rate", type=float, default=1.0, help="playback rate factor (default 1)")
    p.add_argument("--loop", action="store_true", help="play again from the start when done")
    p.add_argument("--clock", action="store_true",
                   help="publish the bag time on /clock (rosgraph_msgs/Clock) for use_sim_time")
    p.add_argument("--topics", nargs="+", metavar="TOPIC", help="only these topics")
    p.add_argument("--no-sim", action="store_true", help="do not publish the /sim/ truth topics")
    p.add_argument("--wait-for-subscribers", type=int, default=0, metavar="N",
                   help="before playing, wait until the measurement topics have N subscribers")
    p.add_argument("--wait-timeout", type=float, default=10.0, metavar="S",
                   help="how long --wait-for-subscribers waits (default 10 s)")
    p.add_argument("--delay", type=float, default=0.0, metavar="S",
                   help="sleep S seconds after creating the publishers (discovery)")
    p.add_argument("--linger", type=float, default=5.0, metavar="S",
                   help="after the last message, wait up to S seconds for reliable subscribers "
                        "to acknowledge everything (default 5)")
    p.add_argument("--namespace", metavar="NS",
                   help="publish a one-wheel bag's topics under NS (/wheel/wrench -> "
                        "NS/wheel/wrench; /clock stays global); a bag of several wheels keeps "
                        "its recorded names")
    p.add_argument("--quiet", action="store_true", help="no progress lines on stderr")
    return p


def run(args) -> int:
    from ..cli import CommandError

    if not args.rate > 0:
        raise CommandError(f"--rate must be > 0 (got {args.rate:g})")
    for opt, v in (("--delay", args.delay), ("--linger", args.linger),
                   ("--wait-timeout", args.wait_timeout), ("--wait-for-subscribers",
                                                           args.wait_for_subscribers)):
        if not 0 <= v < float("inf"):
            raise CommandError(f"{opt} must be a finite number >= 0 (got {v:g})")
    topics = args.topics
    infos = bagio.bag_topics(args.bag)          # one-line BagError for a bad path/bag
    if args.no_sim:
        topics = [t for t in (topics or [i.name for i in infos]) if not t.startswith("/sim/")]
    if args.namespace is not None:
        from ..nodes.replay import namespaced_names     # refuse before starting DDS
        try:
            namespaced_names([i.name for i in infos], args.namespace, args.bag)
        except bagio.BagError as exc:
            raise CommandError(str(exc)) from None
    try:
        from ..nodes.replay import run_replay
    except ImportError as exc:
        raise CommandError(f"replay needs rclpy ({exc})") from None
    stats = run_replay(args.bag, rate=args.rate, loop=args.loop, clock=args.clock, topics=topics,
                       wait_for_subscribers=args.wait_for_subscribers,
                       wait_timeout_s=args.wait_timeout, delay_s=args.delay,
                       linger_s=args.linger, quiet=args.quiet, namespace=args.namespace)
    return 130 if stats.interrupted else 0
