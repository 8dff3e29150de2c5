"""`python -m stair_grasp.api`: run the HTTP API and the job executive."""

from stair_grasp.api.service import main

raise SystemExit(main())
