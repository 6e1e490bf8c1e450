"""``python -m policies.teleop``: a person drives the Jaco in the MuJoCo viewer."""

from policies.teleop.session import main

if __name__ == "__main__":
    main()
