"""``face-filter dataset generate``: a synthetic database in UPNA's exact layout
(:func:`face_filter.data.synthetic.generate_database`)."""

from __future__ import annotations

from pathlib import Path

from face_filter.cli_args import add_selection_arguments, int_in


def add_parser(subparsers) -> None:
    """Add the ``dataset`` subcommand (``func=run``) to ``face-filter``'s subparsers."""
    p = subparsers.add_parser("dataset", help="synthetic UPNA-like database")
    p.set_defaults(func=run)
    dsub = p.add_subparsers(dest="dataset_command", required=True, title="subcommands")
    g = dsub.add_parser("generate", help="write a synthetic database in UPNA's exact layout")
    g.add_argument(
        "--out", required=True, type=Path, help="new folder for the database (absent or empty)"
    )
    add_selection_arguments(
        g,
        users=(int_in(1, 99), 10, "number of users, 1..99 (default 10)"),
        videos=(
            int_in(1, 99),
            12,
            "videos per user, 1..99 (default 12; 1-6 guided, 7+ free motion)",
        ),
        frames=(int_in(2), 300, "frames per video, >= 2 (default 300, i.e. 10 s at 30 fps)"),
        seed="faces and motions",
    )


def run(args) -> int:
    """Write the database; print where."""
    from face_filter.data.synthetic import generate_database

    root = generate_database(
        args.out, users=args.users, videos=args.videos, frames=args.frames, seed=args.seed
    )
    print(f"wrote a synthetic UPNA-layout database to {root}")
    return 0
