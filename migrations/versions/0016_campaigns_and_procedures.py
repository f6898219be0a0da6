"""campaign, campaign_drive, test_procedure: campaigns judged against their truth

A campaign is a named set of drives (of any vehicles); a drive may be in several. The test
procedures are rows, seeded with the regulations' and one lab example, so a team adds its own
without a release (issue 23).

Revision ID: 0016
Revises: 0015
Create Date: 2026-12-23 19:00:00
"""

from datetime import UTC, datetime

import sqlalchemy as sa
from alembic import op

revision = "0016"
down_revision = "0015"
branch_labels = None
depends_on = None

# The regulations' TPMS tests as this product judges them: the time limit counts driving
# within the speed band from the loss's start (the regulations' "cumulative driving time").
PROCEDURES = [
    (
        "UN R141 / R64: one tire",
        "One tire 20 % below its nominal: warned within 10 minutes of cumulative driving at "
        "40-120 km/h (UN R141 paragraph 5 and Annex 3; R64's TPMS annex is alike).",
        20.0,
        1,
        1,
        600.0,
        40.0,
        120.0,
    ),
    (
        "UN R141 / R64: all four tires",
        "All four tires 20 % below their nominal (the diffusion test): warned within 60 "
        "minutes of cumulative driving at 40-120 km/h.",
        20.0,
        4,
        4,
        3600.0,
        40.0,
        120.0,
    ),
    (
        "FMVSS 138",
        "One to four tires 25 % below the placard pressure: warned within 20 minutes of "
        "cumulative driving at 50-100 km/h (49 CFR 571.138, S6).",
        25.0,
        1,
        4,
        1200.0,
        50.0,
        100.0,
    ),
    (
        "Lab: 15 % in one tire within 60 s",
        "An example of a team's own procedure: edit or delete it.",
        15.0,
        1,
        1,
        60.0,
        30.0,
        200.0,
    ),
]


def upgrade() -> None:
    op.create_table(
        "campaign",
        sa.Column("id", sa.Integer(), nullable=False),
        sa.Column("name", sa.String(length=200), nullable=False),
        sa.Column("description", sa.Text(), nullable=True),
        sa.Column("loss_threshold_pct", sa.Float(), server_default="10", nullable=False),
        sa.Column("created_at", sa.DateTime(), nullable=False),
        sa.CheckConstraint(
            "loss_threshold_pct > 0 AND loss_threshold_pct < 100",
            name=op.f("ck_campaign_threshold_a_percentage"),
        ),
        sa.PrimaryKeyConstraint("id", name=op.f("pk_campaign")),
        sa.UniqueConstraint("name", name=op.f("uq_campaign_name")),
        sqlite_autoincrement=True,
    )
    op.create_table(
        "campaign_drive",
        sa.Column("campaign_id", sa.Integer(), nullable=False),
        sa.Column("drive_id", sa.Integer(), nullable=False),
        sa.Column("added_at", sa.DateTime(), nullable=False),
        sa.ForeignKeyConstraint(
            ["campaign_id"],
            ["campaign.id"],
            name=op.f("fk_campaign_drive_campaign_id_campaign"),
            ondelete="CASCADE",
        ),
        sa.ForeignKeyConstraint(
            ["drive_id"],
            ["drive.id"],
            name=op.f("fk_campaign_drive_drive_id_drive"),
            ondelete="CASCADE",
        ),
        sa.PrimaryKeyConstraint("campaign_id", "drive_id", name=op.f("pk_campaign_drive")),
    )
    with op.batch_alter_table("campaign_drive") as batch_op:
        batch_op.create_index(batch_op.f("ix_campaign_drive_drive_id"), ["drive_id"], unique=False)
    procedure = op.create_table(
        "test_procedure",
        sa.Column("id", sa.Integer(), nullable=False),
        sa.Column("name", sa.String(length=200), nullable=False),
        sa.Column("description", sa.Text(), nullable=True),
        sa.Column("loss_pct", sa.Float(), nullable=False),
        sa.Column("tires_min", sa.Integer(), nullable=False),
        sa.Column("tires_max", sa.Integer(), nullable=False),
        sa.Column("time_limit_s", sa.Float(), nullable=False),
        sa.Column("speed_min_kmh", sa.Float(), nullable=False),
        sa.Column("speed_max_kmh", sa.Float(), nullable=False),
        sa.Column("created_at", sa.DateTime(), nullable=False),
        sa.CheckConstraint(
            "loss_pct > 0 AND loss_pct < 100", name=op.f("ck_test_procedure_loss_a_percentage")
        ),
        sa.CheckConstraint(
            "tires_min >= 1 AND tires_min <= tires_max AND tires_max <= 4",
            name=op.f("ck_test_procedure_tires"),
        ),
        sa.CheckConstraint("time_limit_s > 0", name=op.f("ck_test_procedure_time_limit_positive")),
        sa.CheckConstraint(
            "speed_min_kmh >= 0 AND speed_min_kmh < speed_max_kmh",
            name=op.f("ck_test_procedure_speed_band"),
        ),
        sa.PrimaryKeyConstraint("id", name=op.f("pk_test_procedure")),
        sa.UniqueConstraint("name", name=op.f("uq_test_procedure_name")),
        sqlite_autoincrement=True,
    )
    now = datetime.now(UTC).replace(tzinfo=None)
    op.bulk_insert(
        procedure,
        [
            {
                "name": name,
                "description": description,
                "loss_pct": loss,
                "tires_min": tires_min,
                "tires_max": tires_max,
                "time_limit_s": limit_s,
                "speed_min_kmh": low,
                "speed_max_kmh": high,
                "created_at": now,
            }
            for name, description, loss, tires_min, tires_max, limit_s, low, high in PROCEDURES
        ],
    )


def downgrade() -> None:
    op.drop_table("test_procedure")
    op.drop_table("campaign_drive")
    op.drop_table("campaign")
